//! The query benchmark: D = 32, top-10 by enclosure, galleries of 10⁴, 10⁵ and 10⁶ random
//! boxes; flat scan vs filtered scan vs tree, measured in one run. Runs the default
//! (clustered, 16 places) distribution, then the worst case for pruning (one place).
//!
//! Run: `cargo run --release -p boxoverlap-boxes --example bench_query`

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let config = boxes::bench::QueryBenchConfig::default();
    println!("== gallery of 16 places (default distribution)");
    print!("{}", boxes::bench::run_query_bench(&config)?);
    let mut uniform = config.clone();
    uniform.distribution.places = 1;
    println!("\n== gallery of one place (worst case for pruning)");
    print!("{}", boxes::bench::run_query_bench(&uniform)?);
    Ok(())
}
