//! What every front end runs and shows beyond the core libraries. Mostly the result tables as
//! text, so that every front end shows the same numbers the same way: each function returns
//! what a command prints (tables with comfy-table, and the lines that explain them), and the
//! caller prints it; and the few runs that join several crates (the rankers that need a
//! network, for the localization protocol that does not).
//!
//! - [`metrics`]: Table 1 ([`model::table`] rows), the relation confusion, the rows over
//!   seeds, relative scale;
//! - [`query`]: a query's hits against a gallery;
//! - [`ground_truth`]: a ground truth's histogram and summary, how its run went, a synthetic
//!   sequence's frame kinds;
//! - [`localization`]: the summary of a localization run (or each query's estimate when the
//!   queries have no poses), the paper's Fig. 5, the recall of a retrieval;
//! - [`rankers`]: the localization rankers that run a network (a checkpoint, the ImageNet
//!   descriptor);
//! - [`training`]: a training run's lines as it goes, and its curves;
//! - [`bench`]: the benchmarks' tables.

pub mod bench;
pub mod ground_truth;
pub mod localization;
pub mod metrics;
pub mod query;
pub mod rankers;
pub mod training;

use comfy_table::{presets::UTF8_FULL_CONDENSED, ContentArrangement, Table};

/// A table with a header row (an array of column names, or a list built at run time), in the
/// style of every table here.
pub fn table(header: impl Into<comfy_table::Row>) -> Table {
    let mut table = Table::new();
    table.load_preset(UTF8_FULL_CONDENSED).set_content_arrangement(ContentArrangement::Dynamic);
    table.set_header(header);
    table
}
