//! A small fuzzing harness for the file readers, shared by `tests/fuzz_readers.rs` and (by
//! path) `crates/boxes/tests/fuzz_gallery.rs`.
//!
//! A [`Target`] is a reader and the files it reads ("slots"), each with valid versions
//! ("variants") to start from. Input `i` is made deterministically from the target's seed and
//! `i`: first every truncation of each small valid file, then 1–6 stacked random mutations of
//! one slot (byte flips, truncation, insertion, deletion, huge integers written over any
//! offset, NaN/inf/huge/negative tokens in text, line edits, structural JSON edits, splices
//! of two variants), then the target's format-aware tweaks (PNG sizes, and fixing PNG CRCs,
//! HDF5 checksums and a gallery's content hash so that the mutations get past them). Every input is written to the same paths and read; the reader must
//! return `Ok` or an error naming its file — a panic or an unclear error is a failure
//! reported with the input's index, its mutations and an excerpt.
//!
//! Each test runs its inputs in a child process (the test binary itself, re-run for that one
//! test) under `ulimit -v`, so that a reader that tries a huge allocation aborts instead of
//! succeeding virtually, and the parent watches its progress: a child that aborts, crashes
//! or makes no progress for [`STALL`] is re-run from its last checkpoint one input at a time
//! to name the input, and the test fails with it. [`isolated`] runs a regression test so.
//!
//! Environment: `FUZZ_CASES` overrides the inputs per slot (e.g. 2000 for a quick run, or
//! 1000000 for a long one);
//! `FUZZ_DUMP=<folder>` writes the input that crashed or hung a reader there.
//!
//! The random numbers come from SplitMix64 rather than `rand`, so that the boxes crate needs
//! no new dev-dependency for its copy.

#![allow(dead_code)]

use std::io::{BufRead, BufReader};
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

/// Inputs per slot unless `FUZZ_CASES` says otherwise.
pub const CASES: usize = 100_000;
/// A child without progress for this long is taken to hang (inputs take micro- to
/// milliseconds, even on a loaded machine).
pub const STALL: Duration = Duration::from_secs(120);
/// Virtual memory of the child, in KiB: with the test binary's own ~140 MiB (threads' stacks
/// and arenas included), any allocation of more than about 300 MiB fails — and aborts the
/// child. The inputs are a few KiB: no reader needs more than a few MiB for them.
pub const MEMORY_LIMIT_KIB: u64 = 448 * 1024;
/// Files up to this size are also read truncated at every length.
pub const SWEEP_MAX: usize = 4096;
/// Progress lines of the child, every this many inputs.
const EVERY: usize = 512;
const CHILD: &str = "BOXOVERLAP_FUZZ_CHILD";
const PROGRESS: &str = "@fuzz-progress ";
const REPORT: &str = "@fuzz-report ";
const FOLDER: &str = "@fuzz-folder ";

/// A temporary folder, on tmpfs where there is one: the inputs are rewritten hundreds of
/// thousands of times, and ext4 flushes a file truncated and rewritten on close.
pub fn tempdir() -> tempfile::TempDir {
    let shm = std::path::Path::new("/dev/shm");
    (shm.is_dir().then(|| tempfile::tempdir_in(shm).ok()).flatten())
        .unwrap_or_else(|| tempfile::tempdir().unwrap())
}

// ---- random numbers ---------------------------------------------------------------------------

/// SplitMix64.
#[derive(Debug, Clone)]
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Self {
        Self(seed)
    }

    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    /// Uniform in `0..n` (`n` > 0).
    pub fn below(&mut self, n: usize) -> usize {
        assert!(n > 0);
        ((u128::from(self.next_u64()) * n as u128) >> 64) as usize
    }

    /// Uniform in `range` (not empty).
    pub fn range(&mut self, range: std::ops::Range<usize>) -> usize {
        range.start + self.below(range.end - range.start)
    }

    pub fn chance(&mut self, p: f64) -> bool {
        ((self.next_u64() >> 11) as f64 / (1u64 << 53) as f64) < p
    }

    pub fn pick<'a, T>(&mut self, items: &'a [T]) -> &'a T {
        &items[self.below(items.len())]
    }

    pub fn byte(&mut self) -> u8 {
        self.next_u64() as u8
    }
}

// ---- targets ----------------------------------------------------------------------------------

/// How a slot's file is mutated.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    Binary,
    /// Whitespace-separated tokens in lines.
    Text,
    /// Comma- and whitespace-separated tokens in lines.
    Csv,
    /// JSON (also edited structurally) or JSON lines.
    Json,
}

/// One file of a reader's input.
#[derive(Debug, Clone)]
pub struct Slot {
    pub path: PathBuf,
    pub kind: Kind,
}

impl Slot {
    pub fn new(path: impl Into<PathBuf>, kind: Kind) -> Self {
        Self { path: path.into(), kind }
    }
}

/// One generated input: slot `slot` of variant `variant`, mutated, and companion files
/// (`extra`) that replace other slots of the variant (e.g. a header holding the mutated
/// file's hash).
#[derive(Debug, Clone)]
pub struct Input {
    pub variant: usize,
    pub slot: usize,
    pub bytes: Vec<u8>,
    pub extra: Vec<(usize, Vec<u8>)>,
    pub ops: Vec<String>,
}

/// Format-aware mutations and fix-ups applied after the generic ones.
pub type Tweak = Box<dyn Fn(&mut Input, &mut Rng)>;
/// Reads the slots' files; `Err` carries the reader's error message.
pub type Reader = Box<dyn FnMut() -> Result<(), String>>;

/// A reader and its files.
pub struct Target {
    pub name: &'static str,
    pub seed: u64,
    /// Inputs per slot ([`CASES`] unless two slots share a format and parser).
    pub cases: usize,
    pub slots: Vec<Slot>,
    /// `variants[v][slot]`: valid (or deliberately refused) files to start from.
    pub variants: Vec<Vec<Vec<u8>>>,
    pub tweak: Option<Tweak>,
    pub read: Reader,
    /// The reader rewrites its input (a resume log): every file is written before each input.
    pub rewrites: bool,
    /// An error must contain one of these (the folder, the file names)…
    pub names: Vec<String>,
    /// …or pass this test.
    pub accept: Option<fn(&str) -> bool>,
    /// Keeps the files' folder alive.
    pub dir: tempfile::TempDir,
}

impl Target {
    pub fn new(name: &'static str, seed: u64, dir: tempfile::TempDir, read: Reader) -> Self {
        let names = vec![dir.path().display().to_string()];
        Self {
            name,
            seed,
            cases: CASES,
            slots: Vec::new(),
            variants: Vec::new(),
            tweak: None,
            read,
            rewrites: false,
            names,
            accept: None,
            dir,
        }
    }

    fn per_slot(&self) -> usize {
        env_usize("FUZZ_CASES").unwrap_or(self.cases)
    }

    pub fn total(&self) -> usize {
        self.per_slot() * self.slots.len()
    }

    /// Input `index`, deterministically.
    pub fn input(&self, index: usize) -> Input {
        let slots = self.slots.len();
        let (slot, k) = (index % slots, index / slots);
        let kind = self.slots[slot].kind;
        // Every truncation of the small files first (at most half of the slot's inputs).
        if k < self.per_slot() / 2 {
            let mut sweep = k;
            for (variant, files) in self.variants.iter().enumerate() {
                let len = files[slot].len();
                if len > SWEEP_MAX {
                    continue;
                }
                if sweep < len {
                    let ops = vec![format!("truncated to {sweep} of {len} bytes")];
                    return Input {
                        variant,
                        slot,
                        bytes: files[slot][..sweep].to_vec(),
                        extra: Vec::new(),
                        ops,
                    };
                }
                sweep -= len;
            }
        }
        let mut rng = Rng::new(self.seed ^ (index as u64).wrapping_mul(0xd134_2543_de82_ef95));
        let variant = rng.below(self.variants.len());
        let mut input = Input {
            variant,
            slot,
            bytes: self.variants[variant][slot].clone(),
            extra: Vec::new(),
            ops: Vec::new(),
        };
        if kind == Kind::Json && rng.chance(0.6) {
            json_mutation(&mut input, &mut rng);
        }
        let mut count = 1;
        while count < 6 && rng.chance(0.5) {
            count += 1;
        }
        for _ in 0..count {
            let others: Vec<&[u8]> = self.variants.iter().map(|v| v[slot].as_slice()).collect();
            match kind {
                Kind::Binary => binary_mutation(&mut input, &mut rng, &others),
                _ if rng.chance(0.15) => binary_mutation(&mut input, &mut rng, &others),
                Kind::Text => text_mutation(&mut input, &mut rng, b" \t"),
                Kind::Csv => text_mutation(&mut input, &mut rng, b" \t,"),
                Kind::Json => text_mutation(&mut input, &mut rng, b" \t,:[]{}"),
            }
        }
        if let Some(tweak) = &self.tweak {
            tweak(&mut input, &mut rng);
        }
        input
    }

    /// The input in words: slot, mutations and an excerpt.
    pub fn describe(&self, index: usize) -> String {
        let input = self.input(index);
        format!(
            "input #{index} of {}: variant {} of {}, mutated by [{}], {} bytes:\n{}",
            self.name,
            input.variant,
            self.slots[input.slot].path.display(),
            input.ops.join("; "),
            input.bytes.len(),
            excerpt(&input.bytes)
        )
    }

    fn write(&self, input: &Input, on_disk: &mut [Option<Vec<u8>>]) {
        for (s, slot) in self.slots.iter().enumerate() {
            let want = if s == input.slot {
                &input.bytes
            } else if let Some((_, bytes)) = input.extra.iter().find(|(e, _)| *e == s) {
                bytes
            } else {
                &self.variants[input.variant][s]
            };
            if self.rewrites || on_disk[s].as_ref() != Some(want) {
                std::fs::write(&slot.path, want).unwrap();
                on_disk[s] = Some(want.clone());
            }
        }
    }
}

/// Text when the bytes are mostly printable (the first 600 characters), else hex (the first
/// 160 bytes).
pub fn excerpt(bytes: &[u8]) -> String {
    let text = String::from_utf8_lossy(bytes);
    let printable = text.chars().filter(|c| !c.is_control() || c.is_whitespace()).count();
    if printable * 10 >= text.chars().count() * 9 {
        let mut s: String = text.chars().take(600).collect();
        if text.chars().count() > 600 {
            s.push_str(" …");
        }
        format!("    text: {s:?}")
    } else {
        let hex: Vec<String> = bytes.iter().take(160).map(|b| format!("{b:02x}")).collect();
        let more = if bytes.len() > 160 { " …" } else { "" };
        format!("    hex: {}{more}", hex.join(" "))
    }
}

// ---- mutations --------------------------------------------------------------------------------

/// Integers that break counts, sizes and ids.
pub const INTS: [u64; 22] = [
    0,
    1,
    2,
    3,
    7,
    0x7f,
    0x80,
    0xff,
    0xffff,
    0x7fff_ffff,
    0x8000_0000,
    0xffff_ffff,
    1 << 32,
    1_000_000_000,
    1 << 40,
    1 << 60,
    i64::MAX as u64,
    1 << 63,
    u64::MAX,
    u64::MAX - 1,
    (-2i64) as u64,
    1_000_000_000_000_000_000,
];

pub const FLOATS: [f64; 15] = [
    f64::NAN,
    f64::INFINITY,
    f64::NEG_INFINITY,
    0.0,
    -0.0,
    1.0,
    -1.0,
    0.5,
    1e308,
    -1e308,
    f64::MAX,
    f64::MIN_POSITIVE,
    5e-324,
    1e-300,
    2.0,
];

/// Tokens that break text parsers: NaN, infinities, huge, negative, malformed numbers.
pub const TOKENS: [&str; 62] = [
    "nan",
    "NaN",
    "-nan",
    "inf",
    "-inf",
    "+inf",
    "infinity",
    "-Infinity",
    "0",
    "-0",
    "1",
    "-1",
    "+1",
    "0.5",
    "-0.5",
    "1e308",
    "-1e308",
    "1e309",
    "-1e309",
    "5e-324",
    "1e-400",
    "2.5e-310",
    "4294967295",
    "4294967296",
    "-4294967296",
    "2147483648",
    "-2147483649",
    "18446744073709551615",
    "18446744073709551616",
    "9223372036854775807",
    "-9223372036854775808",
    "1152921504606846976",
    "1000000000",
    "99999999999999999999999999999999",
    "0x10",
    "1e",
    "e5",
    ".",
    "-",
    "+",
    "--1",
    "1.2.3",
    "\u{ff11}",
    "\u{2212}1",
    "#",
    "",
    "\u{0}",
    "\u{feff}",
    "true",
    "null",
    "[]",
    "{}",
    "\"\"",
    ",",
    "&",
    "sequence",
    "sequence0",
    "sequence99999999999",
    "seq-01",
    "../x",
    "/",
    "\u{e9}",
];

fn random_number_token(rng: &mut Rng) -> String {
    match rng.below(5) {
        0 => format!("{}", rng.next_u64() >> rng.below(64)),
        1 => format!("-{}", rng.next_u64() >> rng.below(64)),
        2 => format!("{:e}", f64::from_bits(rng.next_u64())),
        3 => {
            format!("{}", (rng.next_u64() as f64 / u64::MAX as f64 - 0.5) * 10f64.powi(rng.below(12) as i32))
        }
        _ => {
            let digits = rng.range(20..400);
            let lead = if rng.chance(0.5) { "-" } else { "" };
            format!("{lead}1{}", "0".repeat(digits))
        }
    }
}

fn binary_mutation(input: &mut Input, rng: &mut Rng, others: &[&[u8]]) {
    let b = &mut input.bytes;
    let len = b.len();
    let op = if len == 0 { 3 } else { rng.below(11) };
    match op {
        0 => {
            let (pos, bit) = (rng.below(len), rng.below(8));
            b[pos] ^= 1 << bit;
            input.ops.push(format!("flip bit {bit} of byte {pos}"));
        }
        1 => {
            let pos = rng.below(len);
            let random = rng.byte();
            let v = *rng.pick(&[0u8, 0xff, 0x7f, 0x80, 1, 0x26, 0x0a, random]);
            b[pos] = v;
            input.ops.push(format!("byte {pos} = {v:#04x}"));
        }
        2 => {
            let at = rng.below(len);
            b.truncate(at);
            input.ops.push(format!("truncate to {at}"));
        }
        3 => {
            let pos = rng.below(len + 1);
            let n = rng.range(1..17);
            let new: Vec<u8> = (0..n).map(|_| rng.byte()).collect();
            b.splice(pos..pos, new);
            input.ops.push(format!("insert {n} random bytes at {pos}"));
        }
        4 => {
            let pos = rng.below(len);
            let n = rng.range(1..17).min(len - pos);
            b.drain(pos..pos + n);
            input.ops.push(format!("delete {n} bytes at {pos}"));
        }
        5 | 6 => {
            let v = if rng.chance(0.8) { *rng.pick(&INTS) } else { rng.next_u64() };
            let width = *rng.pick(&[4usize, 8]);
            let pos = rng.below(len);
            let bytes = if rng.chance(0.85) { v.to_le_bytes() } else { v.to_be_bytes() };
            let bytes = if width == 4 { (v as u32).to_le_bytes().to_vec() } else { bytes.to_vec() };
            let end = (pos + width).min(len);
            b[pos..end].copy_from_slice(&bytes[..end - pos]);
            input.ops.push(format!("u{} {v:#x} at {pos}", width * 8));
        }
        7 => {
            let v = *rng.pick(&FLOATS);
            let pos = rng.below(len);
            let bytes =
                if rng.chance(0.5) { v.to_le_bytes().to_vec() } else { (v as f32).to_le_bytes().to_vec() };
            let end = (pos + bytes.len()).min(len);
            b[pos..end].copy_from_slice(&bytes[..end - pos]);
            input.ops.push(format!("f{} {v} at {pos}", bytes.len() * 8));
        }
        8 => {
            let from = rng.below(len);
            let n = rng.range(1..65).min(len - from);
            let chunk = b[from..from + n].to_vec();
            let to = rng.below(len + 1);
            b.splice(to..to, chunk);
            input.ops.push(format!("copy {n} bytes from {from} to {to}"));
        }
        9 => {
            let other = rng.pick(others);
            let cut = rng.below(len + 1);
            let other_cut = rng.below(other.len() + 1);
            b.truncate(cut);
            b.extend_from_slice(&other[other_cut..]);
            input.ops.push(format!("splice at {cut} with another variant from {other_cut}"));
        }
        _ => {
            let pos = rng.below(len);
            let n = rng.range(1..33).min(len - pos);
            let v = *rng.pick(&[0u8, 0xff]);
            b[pos..pos + n].fill(v);
            input.ops.push(format!("fill {n} bytes at {pos} with {v:#04x}"));
        }
    }
}

/// Byte spans of the tokens (runs of non-separators).
fn token_spans(b: &[u8], seps: &[u8]) -> Vec<(usize, usize)> {
    let is_sep = |c: u8| c == b'\n' || c == b'\r' || seps.contains(&c);
    let mut spans = Vec::new();
    let mut start = None;
    for (i, &c) in b.iter().enumerate() {
        match (is_sep(c), start) {
            (false, None) => start = Some(i),
            (true, Some(s)) => {
                spans.push((s, i));
                start = None;
            }
            _ => {}
        }
    }
    if let Some(s) = start {
        spans.push((s, b.len()));
    }
    spans
}

/// Byte spans of the lines, each with its `\n`.
fn line_spans(b: &[u8]) -> Vec<(usize, usize)> {
    let mut spans = Vec::new();
    let mut start = 0;
    for (i, &c) in b.iter().enumerate() {
        if c == b'\n' {
            spans.push((start, i + 1));
            start = i + 1;
        }
    }
    if start < b.len() {
        spans.push((start, b.len()));
    }
    spans
}

fn text_mutation(input: &mut Input, rng: &mut Rng, seps: &[u8]) {
    let b = &mut input.bytes;
    let tokens = token_spans(b, seps);
    let lines = line_spans(b);
    let op = rng.below(14);
    if tokens.is_empty() || lines.is_empty() {
        let t = rng.pick(&TOKENS).to_string();
        b.extend_from_slice(t.as_bytes());
        input.ops.push(format!("append {t:?}"));
        return;
    }
    let (ts, te) = *rng.pick(&tokens);
    let (ls, le) = *rng.pick(&lines);
    let token = String::from_utf8_lossy(&b[ts..te]).into_owned();
    match op {
        0..=2 => {
            let new = if rng.chance(0.7) { rng.pick(&TOKENS).to_string() } else { random_number_token(rng) };
            b.splice(ts..te, new.bytes());
            input.ops.push(format!("token {token:?} at {ts} → {new:?}"));
        }
        3 => {
            let new = match rng.below(4) {
                0 => format!("-{token}"),
                1 => format!("{token}e999"),
                2 => format!("{token}{token}"),
                _ => format!("{token}.5"),
            };
            b.splice(ts..te, new.bytes());
            input.ops.push(format!("token {token:?} at {ts} → {new:?}"));
        }
        4 => {
            b.drain(ts..te);
            input.ops.push(format!("delete token {token:?} at {ts}"));
        }
        5 => {
            let copy = format!(" {token}");
            b.splice(te..te, copy.bytes());
            input.ops.push(format!("repeat token {token:?} at {ts}"));
        }
        6 => {
            let (os, oe) = *rng.pick(&tokens);
            if (os, oe) != (ts, te) {
                let (first, second) = if os < ts { ((os, oe), (ts, te)) } else { ((ts, te), (os, oe)) };
                let a = b[first.0..first.1].to_vec();
                let c = b[second.0..second.1].to_vec();
                b.splice(second.0..second.1, a);
                b.splice(first.0..first.1, c);
                input.ops.push(format!("swap tokens at {} and {}", first.0, second.0));
            }
        }
        7 => {
            b.drain(ls..le);
            input.ops.push(format!("delete line at {ls}"));
        }
        8 => {
            let line = b[ls..le].to_vec();
            let n = rng.range(1..4);
            for _ in 0..n {
                b.splice(le..le, line.iter().copied());
            }
            input.ops.push(format!("repeat line at {ls} {n} times"));
        }
        9 => {
            let new = match rng.below(6) {
                0 => String::new(),
                1 => "# comment".into(),
                2 => "\r".into(),
                3 => rng.pick(&TOKENS).to_string(),
                4 => {
                    (0..rng.range(1..20)).map(|_| rng.pick(&TOKENS).to_string()).collect::<Vec<_>>().join(" ")
                }
                _ => random_number_token(rng),
            };
            let at = if rng.chance(0.5) { ls } else { le };
            b.splice(at..at, format!("{new}\n").into_bytes());
            input.ops.push(format!("insert line {new:?} at {at}"));
        }
        10 => {
            if let Some(nl) = b[ls..le].iter().position(|&c| c == b'\n') {
                b.remove(ls + nl);
                input.ops.push(format!("join the line at {ls} with the next"));
            }
        }
        11 => {
            let pos = rng.range(ts..te);
            let c = *rng.pick(b"0123456789-+.eE#nNi \t\n\0&,\"\xff");
            if rng.chance(0.5) {
                b[pos] = c;
                input.ops.push(format!("byte {pos} of token {token:?} = {c:#04x}"));
            } else {
                b.insert(pos, c);
                input.ops.push(format!("insert {c:#04x} at {pos} in token {token:?}"));
            }
        }
        12 => {
            let new = random_number_token(rng);
            b.splice(ts..te, new.bytes());
            input.ops.push(format!("token {token:?} at {ts} → {new:?}"));
        }
        _ => {
            if rng.chance(0.5) {
                b.splice(0..0, "\u{feff}".bytes());
                input.ops.push("byte-order mark".into());
            } else {
                let crlf: Vec<u8> =
                    b.iter().flat_map(|&c| if c == b'\n' { vec![b'\r', b'\n'] } else { vec![c] }).collect();
                *b = crlf;
                input.ops.push("CRLF line ends".into());
            }
        }
    }
}

#[derive(Debug, Clone)]
enum Step {
    Key(String),
    Index(usize),
}

fn json_paths(v: &serde_json::Value, here: &mut Vec<Step>, out: &mut Vec<Vec<Step>>) {
    out.push(here.clone());
    match v {
        serde_json::Value::Array(items) => {
            for (i, item) in items.iter().enumerate() {
                here.push(Step::Index(i));
                json_paths(item, here, out);
                here.pop();
            }
        }
        serde_json::Value::Object(map) => {
            for (k, item) in map {
                here.push(Step::Key(k.clone()));
                json_paths(item, here, out);
                here.pop();
            }
        }
        _ => {}
    }
}

fn json_at<'a>(mut v: &'a mut serde_json::Value, path: &[Step]) -> &'a mut serde_json::Value {
    for step in path {
        v = match step {
            Step::Key(k) => &mut v[k.as_str()],
            Step::Index(i) => &mut v[*i],
        };
    }
    v
}

fn path_text(path: &[Step]) -> String {
    let parts: Vec<String> = path
        .iter()
        .map(|s| match s {
            Step::Key(k) => format!(".{k}"),
            Step::Index(i) => format!("[{i}]"),
        })
        .collect();
    if parts.is_empty() {
        "$".into()
    } else {
        format!("${}", parts.concat())
    }
}

/// Structural edits of a JSON document, or of one line of a JSON-lines file.
fn json_mutation(input: &mut Input, rng: &mut Rng) {
    use serde_json::{json, Value};
    let lines = line_spans(&input.bytes);
    let whole = serde_json::from_slice::<Value>(&input.bytes).is_ok();
    let (start, end) = if whole || lines.is_empty() { (0, input.bytes.len()) } else { *rng.pick(&lines) };
    let Ok(mut v) = serde_json::from_slice::<Value>(&input.bytes[start..end]) else { return };
    for _ in 0..rng.range(1..4) {
        let mut paths = Vec::new();
        json_paths(&v, &mut Vec::new(), &mut paths);
        let path = rng.pick(&paths).clone();
        let node = json_at(&mut v, &path);
        let what = match (rng.below(4), &mut *node) {
            (0, Value::Array(items)) if !items.is_empty() => {
                let i = rng.below(items.len());
                match rng.below(4) {
                    0 => {
                        items.remove(i);
                        "remove an element"
                    }
                    1 => {
                        let copy = items[i].clone();
                        for _ in 0..rng.range(1..8) {
                            items.push(copy.clone());
                        }
                        "repeat an element"
                    }
                    2 => {
                        items.reverse();
                        "reverse"
                    }
                    _ => {
                        items.clear();
                        "clear"
                    }
                }
            }
            (0, Value::Object(map)) if !map.is_empty() => {
                let key = map.keys().nth(rng.below(map.len())).cloned().unwrap_or_default();
                if rng.chance(0.5) {
                    map.remove(&key);
                    "remove a key"
                } else {
                    map.insert("unknown_field".into(), json!(1));
                    "add an unknown key"
                }
            }
            _ => {
                *node = match rng.below(9) {
                    0..=2 => json!(*rng.pick(&INTS)),
                    3 => json!(-(rng.range(1..1000) as i64)),
                    4 => json!(*rng.pick(&[i64::MIN, -1, i64::MAX])),
                    5 => json!(*rng.pick(&[1e300, -1e300, 0.5, -0.0, 1.5, 1e-300])),
                    6 => json!(*rng.pick(&["", "x", "NaN", "a b", "../../x", "all", "nonzero"])),
                    7 => rng.pick(&[Value::Null, json!(true), json!([]), json!({})]).clone(),
                    _ => json!([*rng.pick(&INTS), *rng.pick(&INTS)]),
                };
                "replace"
            }
        };
        input.ops.push(format!("json {} at {}", what, path_text(&path)));
    }
    let text = if whole && rng.chance(0.5) {
        serde_json::to_vec_pretty(&v).unwrap_or_default()
    } else {
        serde_json::to_vec(&v).unwrap_or_default()
    };
    input.bytes.splice(
        start..end,
        text.into_iter().chain((end > start && input.bytes[end - 1] == b'\n').then_some(b'\n')),
    );
}

// ---- running ------------------------------------------------------------------------------------

/// Runs `target` (the body of the test `test`): in a supervised child process, or, in that
/// child, the inputs themselves.
pub fn fuzz(test: &str, mut target: Target) {
    if std::env::var_os(CHILD).is_some() {
        run_child(&mut target);
    } else {
        supervise(test, &target);
    }
}

/// Runs `body` (the body of the test `test`) in a child process under the same memory limit
/// and stall watch as the fuzz inputs: for regression tests whose bug, were it back, would
/// try a huge allocation or hang.
pub fn isolated(test: &str, body: impl FnOnce()) {
    if std::env::var_os(CHILD).is_some() {
        body();
        return;
    }
    let child = spawn_child(test, 0, 1, 1);
    match child.exit {
        Exit::Passed => {}
        Exit::Reported => panic!("{test} failed:\n{}", child.tail.join("\n")),
        Exit::Crashed { stalled, .. } => panic!(
            "{test} {} (a huge allocation under `ulimit -v`, an endless loop, …):\n{}",
            if stalled { "hung" } else { "crashed" },
            child.tail.join("\n")
        ),
    }
}

fn env_usize(name: &str) -> Option<usize> {
    std::env::var(name).ok().and_then(|v| v.parse().ok())
}

fn panic_message(payload: &(dyn std::any::Any + Send)) -> String {
    payload
        .downcast_ref::<&str>()
        .map(|s| (*s).to_owned())
        .or_else(|| payload.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "(non-text panic)".into())
}

fn run_child(t: &mut Target) {
    let total = t.total();
    let from = env_usize("FUZZ_FROM").unwrap_or(0);
    let to = env_usize("FUZZ_TO").unwrap_or(total).min(total);
    let every = env_usize("FUZZ_EVERY").unwrap_or(EVERY).max(1);
    // Panics are caught and reported with their input; keep the default hook's output
    // (and its location) out of the way, but remember where each panic happened.
    static LOCATION: std::sync::Mutex<String> = std::sync::Mutex::new(String::new());
    let default_hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(|info| {
        if let Some(l) = info.location() {
            *LOCATION.lock().unwrap_or_else(|e| e.into_inner()) = format!("{}:{}", l.file(), l.line());
        }
    }));
    // For the parent to remove should this process die.
    eprintln!("{FOLDER}{}", t.dir.path().display());
    let mut on_disk = vec![None; t.slots.len()];
    let (mut ok, mut err) = (vec![0usize; t.slots.len()], vec![0usize; t.slots.len()]);
    let mut failures: Vec<String> = Vec::new();
    let mut failed = 0;
    let mut slowest = (Duration::ZERO, 0);
    let started = Instant::now();
    for i in from..to {
        if (i - from).is_multiple_of(every) {
            eprintln!("{PROGRESS}{i}");
        }
        let input = t.input(i);
        t.write(&input, &mut on_disk);
        if t.rewrites {
            on_disk.iter_mut().for_each(|d| *d = None);
        }
        let start = Instant::now();
        let outcome = catch_unwind(AssertUnwindSafe(|| (t.read)()));
        slowest = slowest.max((start.elapsed(), i));
        let problem = match outcome {
            Ok(Ok(())) => {
                ok[input.slot] += 1;
                None
            }
            Ok(Err(message)) => {
                err[input.slot] += 1;
                let named = t.names.iter().any(|n| message.contains(n.as_str()));
                (!named && !t.accept.is_some_and(|accept| accept(&message)))
                    .then(|| format!("an error that names none of {:?}: {message}", t.names))
            }
            Err(payload) => {
                let at = LOCATION.lock().unwrap_or_else(|e| e.into_inner()).clone();
                Some(format!("PANIC at {at}: {}", panic_message(&*payload)))
            }
        };
        if let Some(problem) = problem {
            failed += 1;
            if failures.len() < 12 {
                failures.push(format!("{problem}\n  {}", t.describe(i)));
            }
        }
    }
    std::panic::set_hook(default_hook);
    let per_slot: Vec<String> = t
        .slots
        .iter()
        .enumerate()
        .map(|(s, slot)| {
            let file = slot.path.file_name().map(|f| f.to_string_lossy().into_owned()).unwrap_or_default();
            format!("{file}: {} ({} Ok, {} Err)", ok[s] + err[s], ok[s], err[s])
        })
        .collect();
    // Peak virtual memory and resident set of the child (Linux).
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    let peak: Vec<&str> = status
        .lines()
        .filter(|l| l.starts_with("VmPeak") || l.starts_with("VmHWM"))
        .map(|l| l.trim())
        .collect();
    eprintln!(
        "{REPORT}{}: {} inputs in {:.1} s [{}]; slowest #{} in {:.1} ms; {}",
        t.name,
        to - from,
        started.elapsed().as_secs_f64(),
        per_slot.join(", "),
        slowest.1,
        slowest.0.as_secs_f64() * 1e3,
        peak.join(", ").replace('\t', " ")
    );
    if !failures.is_empty() {
        let report = format!("{}: {failed} of {} inputs failed:\n{}", t.name, to - from, failures.join("\n"));
        eprintln!("{REPORT}{}", report.replace('\n', &format!("\n{REPORT}")));
        panic!("{report}");
    }
    if from == 0 && to == total {
        assert!(ok.iter().sum::<usize>() > 0, "{}: no input was read without error", t.name);
    }
}

enum Exit {
    Passed,
    /// The child failed its own checks (panics, unclear errors) and reported them.
    Reported,
    /// Aborted, crashed, or killed after a stall; the last input it started (at least).
    Crashed {
        last: usize,
        stalled: bool,
    },
}

struct Child {
    exit: Exit,
    reports: Vec<String>,
    tail: Vec<String>,
}

fn spawn_child(test: &str, from: usize, to: usize, every: usize) -> Child {
    let exe = std::env::current_exe().expect("test binary");
    let mut cmd = if cfg!(unix) {
        let mut c = Command::new("sh");
        c.arg("-c").arg(format!("ulimit -v {MEMORY_LIMIT_KIB} 2>/dev/null; exec \"$0\" \"$@\"")).arg(exe);
        c
    } else {
        Command::new(exe)
    };
    cmd.args([test, "--exact", "--nocapture", "--test-threads=1"])
        .env(CHILD, "1")
        .env("FUZZ_FROM", from.to_string())
        .env("FUZZ_TO", to.to_string())
        .env("FUZZ_EVERY", every.to_string())
        .env("RAYON_NUM_THREADS", "2")
        .env("MALLOC_ARENA_MAX", "2")
        .env("RUST_BACKTRACE", "0")
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
    let mut child = cmd.spawn().expect("cannot run the test binary as a child");
    let stderr = child.stderr.take().expect("piped");
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stderr).lines() {
            if tx.send(line.unwrap_or_default()).is_err() {
                break;
            }
        }
    });
    let (mut last, mut reports, mut tail, mut stalled) = (from, Vec::new(), Vec::new(), false);
    let mut folder = None;
    loop {
        match rx.recv_timeout(STALL) {
            Ok(line) => {
                if let Some(i) = line.strip_prefix(PROGRESS) {
                    last = i.trim().parse().unwrap_or(last);
                } else if let Some(r) = line.strip_prefix(REPORT) {
                    reports.push(r.to_owned());
                } else if let Some(f) = line.strip_prefix(FOLDER) {
                    folder = Some(PathBuf::from(f));
                } else {
                    tail.push(line);
                    if tail.len() > 40 {
                        tail.remove(0);
                    }
                }
            }
            Err(mpsc::RecvTimeoutError::Timeout) => {
                stalled = true;
                let _ = child.kill();
                break;
            }
            Err(mpsc::RecvTimeoutError::Disconnected) => break,
        }
    }
    let status = child.wait().expect("child");
    if let Some(folder) = folder.filter(|_| !status.success()) {
        // A child that died did not remove its inputs' folder.
        let _ = std::fs::remove_dir_all(folder);
    }
    let exit = if stalled {
        Exit::Crashed { last, stalled }
    } else if status.success() {
        Exit::Passed
    } else if status.code() == Some(101) {
        // A failed test: the child's own report (or a panic of the harness) says why.
        Exit::Reported
    } else {
        Exit::Crashed { last, stalled }
    };
    if !status.success() {
        tail.push(format!("(child exit: {status})"));
    }
    Child { exit, reports, tail }
}

fn supervise(test: &str, t: &Target) {
    let total = t.total();
    let first = spawn_child(test, 0, total, EVERY);
    match first.exit {
        Exit::Passed => {
            for r in &first.reports {
                println!("{r}");
            }
        }
        // The report, or (when the harness itself failed) what the child wrote.
        Exit::Reported if first.reports.len() > 1 => panic!("{}", first.reports.join("\n")),
        Exit::Reported => panic!("{}\nchild's stderr:\n{}", first.reports.join("\n"), first.tail.join("\n")),
        Exit::Crashed { last, stalled } => {
            // Name the input: rerun from the checkpoint, one progress line per input.
            let again = spawn_child(test, last, (last + EVERY).min(total), 1);
            let (culprit, how) = match again.exit {
                Exit::Crashed { last, stalled } => (Some(last), if stalled { "hung" } else { "crashed" }),
                _ => (None, if stalled { "hung" } else { "crashed" }),
            };
            if let (Some(i), Some(dump)) = (culprit, std::env::var_os("FUZZ_DUMP")) {
                let input = t.input(i);
                let name =
                    t.slots[input.slot].path.file_name().unwrap_or_default().to_string_lossy().into_owned();
                let _ = std::fs::create_dir_all(&dump);
                let _ = std::fs::write(
                    std::path::Path::new(&dump).join(format!("{}-{i}-{name}", t.name)),
                    &input.bytes,
                );
            }
            let what = culprit.map_or_else(
                || format!("somewhere after input #{last} (not reproduced alone)"),
                |i| t.describe(i),
            );
            panic!(
                "{}: the reader {how} (a huge allocation under `ulimit -v`, a stack overflow, an endless \
                 loop, …) on {what}\nchild's stderr:\n{}",
                t.name,
                again.tail.join("\n")
            );
        }
    }
}
