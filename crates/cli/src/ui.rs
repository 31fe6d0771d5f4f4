//! Progress bars, tables, option parsers and the training curves' picture.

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

/// A progress bar per stage of a library run ([`scenes::ground_truth::RunProgress`]), each
/// cleared when the next begins or the run ends; notes are printed above the bar.
#[derive(Default)]
pub struct StageBars(std::sync::Mutex<Option<ProgressBar>>);

impl StageBars {
    fn current(&self) -> Option<ProgressBar> {
        self.0.lock().unwrap_or_else(std::sync::PoisonError::into_inner).clone()
    }
}

impl scenes::ground_truth::RunProgress for StageBars {
    fn stage(&self, what: &str, total: u64) {
        let mut current = self.0.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        if let Some(bar) = current.replace(progress(total, what)) {
            bar.finish_and_clear();
        }
    }

    fn advance(&self, steps: u64) {
        if let Some(bar) = self.current() {
            bar.inc(steps);
        }
    }

    fn note(&self, message: &str) {
        match self.current() {
            Some(bar) => bar.suspend(|| eprintln!("{message}")),
            None => eprintln!("{message}"),
        }
    }
}

impl Drop for StageBars {
    fn drop(&mut self) {
        if let Some(bar) = self.current() {
            bar.finish_and_clear();
        }
    }
}

/// A spinner for work of unknown length (hidden when stderr is not a terminal).
pub fn spinner(what: &str) -> ProgressBar {
    let bar = ProgressBar::new_spinner();
    bar.set_message(what.to_owned());
    bar.enable_steady_tick(std::time::Duration::from_millis(120));
    bar
}

/// A clap value parser for a real number in `range` (a usage error, exit 2, naming the
/// option and the range otherwise).
pub fn real(range: bounds::Real) -> impl Fn(&str) -> Result<f64, String> + Clone + Send + Sync + 'static {
    move |text| range.parse(text).map_err(|e| e.to_string())
}

/// As [`real`], held as an `f32`.
pub fn real_f32(range: bounds::Real) -> impl Fn(&str) -> Result<f32, String> + Clone + Send + Sync + 'static {
    move |text| range.parse_f32(text).map_err(|e| e.to_string())
}

/// A clap value parser for a whole number in `range`, as the type the option holds.
pub fn whole<T>(range: bounds::Whole) -> impl Fn(&str) -> Result<T, String> + Clone + Send + Sync + 'static
where
    T: TryFrom<i128> + Clone + Send + Sync + 'static,
{
    move |text| range.parse::<T>(text).map_err(|e| e.to_string())
}

/// A count of at least 1 ([`bounds::count`]).
pub fn count<T>(what: &'static str) -> impl Fn(&str) -> Result<T, String> + Clone + Send + Sync + 'static
where
    T: TryFrom<i128> + Clone + Send + Sync + 'static,
{
    whole(bounds::count(what))
}

/// A clap value parser for a library value named from its [`bounds::Choice`] table: `--help`
/// lists the names with what each means, and clap refuses others as it refuses any unknown
/// value (exit 2).
pub fn choice<T: bounds::Choice + Clone + Send + Sync>() -> impl clap::builder::TypedValueParser<Value = T> {
    use clap::builder::{PossibleValuesParser, TypedValueParser};
    PossibleValuesParser::new(possible_values::<T>()).map(|name: String| {
        // Only the table's names get here, so the lookup finds one.
        T::CHOICES.iter().find(|(n, _, _)| *n == name).map_or(T::CHOICES[0].2, |(_, _, v)| *v)
    })
}

/// [`choice`] of an overlap measure in [0, 1], for the options that learn, score or rank by
/// one (`train --target`, `eval --target`, `localize --oracle-measure`): a measure that is not
/// an overlap (D2-Net's scale ratio) is left out of `--help` and refused with the reason
/// ([`scenes::Measure::not_an_overlap`]), a usage error (exit 2).
pub fn overlap_measure() -> impl clap::builder::TypedValueParser<Value = scenes::Measure> {
    use clap::builder::{PossibleValuesParser, TypedValueParser};
    let measures = <scenes::Measure as bounds::Choice>::CHOICES.iter().map(|c| c.2);
    let values = possible_values::<scenes::Measure>().zip(measures).map(|(v, m)| v.hide(!m.is_overlap()));
    PossibleValuesParser::new(values).try_map(|name: String| {
        // Only the table's names get here, so the parse succeeds.
        let measure: scenes::Measure = name.parse().unwrap_or(scenes::Measure::Nso);
        measure.not_an_overlap().map_or(Ok(measure), Err)
    })
}

/// A name of [`choice`]'s list, or `all`; the name as given.
pub fn choice_or_all<T: bounds::Choice>() -> clap::builder::PossibleValuesParser {
    use clap::builder::{PossibleValue, PossibleValuesParser};
    PossibleValuesParser::new(possible_values::<T>().chain([PossibleValue::new("all").help("Every one")]))
}

/// The names and helps of a [`bounds::Choice`], for clap.
fn possible_values<T: bounds::Choice>() -> impl Iterator<Item = clap::builder::PossibleValue> {
    T::CHOICES.iter().map(|(name, help, _)| match *help {
        "" => clap::builder::PossibleValue::new(*name),
        help => clap::builder::PossibleValue::new(*name).help(help),
    })
}

/// A usage error found after parsing (options that contradict each other or the input):
/// `main` prints it as clap prints its own and exits 2.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct UsageError(pub String);

/// A [`UsageError`] as the `anyhow::Error` a command returns.
pub fn usage(message: impl Into<String>) -> anyhow::Error {
    UsageError(message.into()).into()
}
