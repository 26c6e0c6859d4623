use clap::Parser;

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
