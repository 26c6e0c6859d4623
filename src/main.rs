use clap::Parser;

// mimalloc keeps freed pages for reuse: burn allocates fresh tensors for every op, and with the
// system allocator 10–15 % of mapper training went to page faults (perf, this machine).
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() -> std::process::ExitCode {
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
