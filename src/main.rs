use clap::Parser;

// mimalloc keeps freed pages for reuse: burn allocates fresh tensors for every op, and with the
// system allocator 10–15 % of mapper training went to page faults (perf, this machine).
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

/// mimalloc v3's `mi_option_purge_delay` (index in `mi_option_e` of libmimalloc-sys 0.1.49).
const MI_OPTION_PURGE_DELAY: libmimalloc_sys::mi_option_t = 15;

fn main() -> std::process::ExitCode {
    // Never hand freed pages back to the OS: each training step frees and reallocates the same
    // ~1 GB of tensors, and re-faulting them (2 MB pages zeroed by the kernel) took ~30 % of a
    // Transformer-mapper step (perf, this machine). Peak memory is unchanged.
    // SAFETY: sets a process-wide mimalloc option before any other thread exists; the option
    // index is the one of the pinned libmimalloc-sys version, and -1 is a valid value for it.
    unsafe { libmimalloc_sys::mi_option_set(MI_OPTION_PURGE_DELAY, -1) };
    let cli = calm::cli::Cli::parse();
    match calm::cli::run(cli) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            let mut src = std::error::Error::source(&e);
            while let Some(s) = src {
                eprintln!("  caused by: {s}");
                src = s.source();
            }
            std::process::ExitCode::from(2)
        }
    }
}
