fn main() {
    eprintln!("experiments: arrives with the experiments issue");
    std::process::exit(2);
}
