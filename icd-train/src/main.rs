fn main() {
    eprintln!("icd-train: training arrives with the icd-train issue");
    std::process::exit(2);
}
