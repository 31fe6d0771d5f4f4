//! Progress bars and tables.

use comfy_table::{presets::UTF8_FULL_CONDENSED, ContentArrangement, Table};
use indicatif::{ProgressBar, ProgressStyle};

/// A progress bar on stderr (hidden when stderr is not a terminal).
pub fn progress(len: u64, what: &str) -> ProgressBar {
    let bar = ProgressBar::new(len);
    bar.set_style(
        ProgressStyle::with_template(
            "{msg:>14} [{bar:40.cyan/blue}] {human_pos}/{human_len} {per_sec} eta {eta}",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar())
        .progress_chars("=> "),
    );
    bar.set_message(what.to_owned());
    bar
}

/// A table with a header row (an array of column names, or a list built at run time).
pub fn table(header: impl Into<comfy_table::Row>) -> Table {
    let mut table = Table::new();
    table.load_preset(UTF8_FULL_CONDENSED).set_content_arrangement(ContentArrangement::Dynamic);
    table.set_header(header);
    table
}

/// An optional number as a CSV cell: six decimals, empty when there is none.
pub fn csv_number(value: Option<f64>) -> String {
    value.map_or(String::new(), |v| format!("{v:.6}"))
}

/// A spinner for work of unknown length (hidden when stderr is not a terminal).
pub fn spinner(what: &str) -> ProgressBar {
    let bar = ProgressBar::new_spinner();
    bar.set_message(what.to_owned());
    bar.enable_steady_tick(std::time::Duration::from_millis(120));
    bar
}

/// Parses `a,b,c,d` (four numbers separated by commas, spaces allowed after them): the form
/// of `--window` and `--query-intrinsics`.
pub fn four_numbers<T: std::str::FromStr>(text: &str) -> Result<[T; 4], String> {
    let values: Vec<T> = text
        .split(',')
        .map(|v| v.trim().parse().map_err(|_| format!("{v:?} is not a number")))
        .collect::<Result<_, _>>()?;
    <[T; 4]>::try_from(values).map_err(|v| format!("expected four numbers `a,b,c,d`, got {}", v.len()))
}

/// Parses a number that `accept` allows; otherwise the error says it is not `what`.
fn number_where(text: &str, accept: impl Fn(f64) -> bool, what: &str) -> Result<f64, String> {
    match text.trim().parse::<f64>() {
        Ok(v) if accept(v) => Ok(v),
        Ok(v) => Err(format!("{v} is not {what}")),
        Err(_) => Err(format!("{text:?} is not a number")),
    }
}

/// A probability, in [0, 1].
pub fn share(text: &str) -> Result<f64, String> {
    number_where(text, |v| (0.0..=1.0).contains(&v), "a share in [0, 1]")
}

/// Parses a finite number of at least 0 (weights, where 0 turns a term off).
pub fn non_negative(text: &str) -> Result<f64, String> {
    number_where(text, |v| v.is_finite() && v >= 0.0, "a finite number ≥ 0")
}

/// Parses a finite number above 0 (lengths and depths, whose 0 or negative values would be
/// accepted by a plain `f64` and fail later, blamed on a file).
pub fn positive_number(text: &str) -> Result<f64, String> {
    number_where(text, |v| v.is_finite() && v > 0.0, "a positive number")
}
