//! `icd-train`: see `icd_train::cli` for the command line.

fn main() -> std::process::ExitCode {
    match icd_train::cli::run(std::env::args_os()) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
