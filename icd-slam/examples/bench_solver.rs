//! Benchmark (not a test): times the pieces of one LM iteration on an 11-frame window from the
//! estimator's noise-free loop. `cargo run --release -p icd-slam --example bench_solver`.
fn main() {
    icd_slam::solver::bench::run();
}
