//! Every numeric option of every subcommand, given the values a careless or hostile user
//! types (0, −1, NaN, ±inf, 1e308, 2^64−1): each run ends with exit 0 (the value is in range
//! and the command did its small job) or 2 (a usage error naming the option), never a panic
//! (101), an abort (134), a signal or an error blamed on something else.
//!
//! The options are found by walking the CLI's clap definition ([`boxoverlap::Cli`]), so an
//! option added later is driven too; each subcommand runs from a small valid invocation
//! over the shared fixture, with the option under test given instead of its base value.

mod common;

use std::any::TypeId;
use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

use clap::CommandFactory;
use common::{copy_tree, fixture, s, SMALL_MODEL};
use rayon::prelude::*;

const HOSTILE: &[&str] = &["0", "-1", "NaN", "inf", "-inf", "1e308", "18446744073709551615"];

/// The types of the values of numeric options (plain numbers and the CLI's forms of them).
fn numeric_types() -> Vec<TypeId> {
    vec![
        TypeId::of::<f64>(),
        TypeId::of::<f32>(),
        TypeId::of::<u64>(),
        TypeId::of::<usize>(),
        TypeId::of::<u32>(),
        TypeId::of::<u16>(),
        TypeId::of::<i64>(),
        TypeId::of::<i32>(),
        TypeId::of::<[f32; 4]>(),
        TypeId::of::<[f64; 4]>(),
        TypeId::of::<[i64; 2]>(),
        TypeId::of::<geometry::Radius>(),
        TypeId::of::<geometry::NormalSupport>(),
        TypeId::of::<geometry::CellGrid>(),
        TypeId::of::<geometry::Intrinsics>(),
        TypeId::of::<scenes::ground_truth::MemoryBudget>(),
    ]
}

/// A small valid invocation of each subcommand (`{scene}`, `{gt}`, `{run}`, `{model}`,
/// `{gallery}`, `{image}`, `{out}` are the fixture's paths), as option–value pairs after the
/// subcommand's words; `None` values are flags or positional arguments.
fn base(words: &str) -> Option<Vec<(&'static str, Option<&'static str>)>> {
    let small: Vec<(&str, Option<&str>)> = SMALL_MODEL.chunks(2).map(|c| (c[0], Some(c[1]))).collect();
    let mut v: Vec<(&str, Option<&str>)> = match words {
        "synth" => vec![
            ("--out", Some("{out}")),
            ("--frames", Some("2")),
            ("--width", Some("16")),
            ("--height", Some("16")),
            ("--supersampling", Some("1")),
        ],
        "overlap" => vec![("{scene}", None), ("--points", Some("50")), ("--out", Some("{out}"))],
        "train" => {
            let mut v = vec![
                ("{scene}", None),
                ("--train-gt", Some("{gt}")),
                ("--out", Some("{out}")),
                ("--steps", Some("1")),
                ("--minutes", Some("0.2")),
            ];
            v.extend(small);
            v
        }
        "average" => vec![("--run", Some("{run}")), ("--out", Some("{out}"))],
        "eval" => vec![
            ("--model", Some("{model}")),
            ("--gt", Some("{gt}")),
            ("{scene}", None),
            ("--pairs", Some("10")),
            ("--cache", Some("{out}/cache")),
        ],
        "embed" => vec![("--model", Some("{model}")), ("--scene", Some("{scene}")), ("--out", Some("{out}"))],
        "query" => vec![
            ("{image}", None),
            ("--model", Some("{model}")),
            ("--gallery", Some("{gallery}")),
            ("--json", Some("{out}/query.json")),
        ],
        "pairs" => vec![
            ("--gallery", Some("{gallery}")),
            ("--out", Some("{out}/pairs.txt")),
            ("--recall-gt", Some("{gt}")),
        ],
        "localize" => vec![
            ("{scene}", None),
            ("--split-block", Some("1")),
            ("--queries", Some("1")),
            ("--baselines", Some("random")),
            ("--out", Some("{out}")),
        ],
        "bench train" => {
            let mut v = vec![("--steps", Some("1")), ("--warmup", Some("0")), ("--rounds", Some("1"))];
            v.extend(small.into_iter().filter(|(o, _)| *o != "--group"));
            v
        }
        "bench query" => {
            vec![
                ("--sizes", Some("200")),
                ("--queries", Some("2")),
                ("--k", Some("2")),
                ("--places", Some("2")),
            ]
        }
        "bench overlap" => {
            vec![
                ("{scene}", None),
                ("--pairs", Some("1")),
                ("--brute-pairs", Some("1")),
                ("--points", Some("50")),
            ]
        }
        "demo" => vec![
            ("--out", Some("{out}")),
            ("--frames", Some("25")),
            ("--width", Some("96")),
            ("--train-steps", Some("1")),
            ("--vector-steps", Some("1")),
        ],
        _ => return None,
    };
    v.shrink_to_fit();
    Some(v)
}

/// `(subcommand words, option)` of every numeric option.
fn numeric_options() -> Vec<(String, String)> {
    fn walk(cmd: &clap::Command, prefix: &str, types: &[TypeId], out: &mut Vec<(String, String)>) {
        for sub in cmd.get_subcommands() {
            let words = if prefix.is_empty() {
                sub.get_name().to_owned()
            } else {
                format!("{prefix} {}", sub.get_name())
            };
            walk(sub, &words, types, out);
        }
        if prefix.is_empty() {
            return;
        }
        for arg in cmd.get_arguments() {
            let Some(long) = arg.get_long() else { continue };
            if !arg.get_action().takes_values() {
                continue;
            }
            let id = arg.get_value_parser().type_id();
            if types.iter().any(|t| id == *t) {
                out.push((prefix.to_owned(), format!("--{long}")));
            }
        }
    }
    let mut out = Vec::new();
    walk(&boxoverlap::Cli::command(), "", &numeric_types(), &mut out);
    out
}

#[test]
fn every_numeric_option_refuses_hostile_values_with_a_usage_error_or_takes_them() {
    let options = numeric_options();
    assert!(options.len() >= 80, "only {} numeric options found: is the walk broken?", options.len());
    let untested: Vec<String> =
        options.iter().filter(|(w, _)| base(w).is_none()).map(|(w, o)| format!("{w} {o}")).collect();
    assert!(untested.is_empty(), "numeric options of subcommands without a base invocation: {untested:?}");
    let pristine = fixture();
    let cases: Vec<(&(String, String), &str)> =
        options.iter().flat_map(|o| HOSTILE.iter().map(move |v| (o, *v))).collect();
    let pool = rayon::ThreadPoolBuilder::new().num_threads(3).build().unwrap();
    let failures: Vec<String> = pool.install(|| {
        cases
            .par_iter()
            .filter_map(|((words, option), value)| run_one(pristine, words, option, value).err())
            .collect()
    });
    assert!(
        failures.is_empty(),
        "{} of {} runs ended otherwise than with exit 0 or 2:\n{}",
        failures.len(),
        cases.len(),
        failures.join("\n")
    );
}

/// Runs `boxoverlap WORDS … OPTION VALUE` on a copy of the fixture.
fn run_one(pristine: &Path, words: &str, option: &str, value: &str) -> Result<(), String> {
    let tmp = tempfile::tempdir().unwrap();
    copy_tree(pristine, tmp.path());
    let root = tmp.path();
    let fill = |t: &str| {
        t.replace("{scene}", s(&root.join("scene")))
            .replace("{gt}", s(&root.join("gt")))
            .replace("{run}", s(&root.join("run")))
            .replace("{model}", s(&root.join("run/last")))
            .replace("{gallery}", s(&root.join("gallery")))
            .replace("{image}", s(&root.join("scene/data/frame-000003.color.png")))
            .replace("{out}", s(&root.join("out")))
    };
    let mut args: Vec<String> = words.split(' ').map(str::to_owned).collect();
    for (name, v) in base(words).unwrap_or_default() {
        if name == option {
            continue;
        }
        args.push(fill(name));
        args.extend(v.map(fill));
    }
    args.push(format!("{option}={value}"));
    let started = Instant::now();
    let mut child = Command::new(env!("CARGO_BIN_EXE_boxoverlap"))
        .args(&args)
        .env("BOXOVERLAP_MALLOC", "default")
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // A value that makes a small job run for minutes is a failure too.
    let limit = Duration::from_secs(300);
    loop {
        if child.try_wait().unwrap().is_some() || started.elapsed() > limit {
            break;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let timed_out = child.try_wait().unwrap().is_none();
    if timed_out {
        child.kill().unwrap();
    }
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    match out.status.code() {
        Some(0) if !timed_out => Ok(()),
        Some(2) if err.contains(option) => Ok(()),
        code => Err(format!(
            "{} → {}: {}",
            args.join(" "),
            if timed_out { "still running after 300 s".to_owned() } else { format!("exit {code:?}") },
            err.lines().filter(|l| !l.trim().is_empty()).take(3).collect::<Vec<_>>().join(" | ")
        )),
    }
}
