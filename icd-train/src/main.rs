//! `icd-train`: see `icd_train::cli` for the command line.

/// jemalloc instead of the system allocator: glibc hands the large blocks that flex allocates
/// for every activation and gradient (7–13 MB each at the default size) back to the OS when
/// they are freed, so every training step page-faults them in again, which was about a
/// quarter of the step's time (`perf`); jemalloc keeps freed pages for reuse. See
/// BENCHMARKS.md (icd-model / icd-train, session 3).
#[global_allocator]
static ALLOCATOR: tikv_jemallocator::Jemalloc = tikv_jemallocator::Jemalloc;

fn main() -> std::process::ExitCode {
    match icd_train::cli::run(std::env::args_os()) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
