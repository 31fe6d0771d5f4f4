//! The compound values a user types: four numbers `a,b,c,d`, a size `HxW`, a `NAME=PATH`.
//! Their errors are plain sentences, for a clap usage error or a Python `ValueError`.

use std::path::PathBuf;

use crate::{Real, INPUT_SIDE};

/// Parses `a,b,c,d` (four values separated by commas, spaces allowed after them): the form
/// of `--window`, `--query-intrinsics` and `--intrinsics`.
pub fn four_numbers<T: std::str::FromStr>(text: &str) -> Result<[T; 4], String> {
    let values: Vec<T> = text
        .split(',')
        .map(|v| v.trim().parse().map_err(|_| format!("{v:?} is not a number")))
        .collect::<Result<_, _>>()?;
    <[T; 4]>::try_from(values).map_err(|v| format!("expected four numbers `a,b,c,d`, got {}", v.len()))
}

/// [`four_numbers`], each in `range`.
pub fn four_in(text: &str, range: Real) -> Result<[f64; 4], String> {
    let mut values = [0.0; 4];
    for (value, given) in values.iter_mut().zip(four_numbers::<String>(text)?) {
        *value = range.parse(&given).map_err(|e| e.to_string())?;
    }
    Ok(values)
}

/// A network input `HxW` in pixels, each side in [`INPUT_SIDE`].
pub fn input_size(text: &str) -> Result<[i64; 2], String> {
    let (h, w) = text.split_once(['x', 'X']).ok_or_else(|| format!("expected HxW, got `{text}`"))?;
    let parse = |v: &str| INPUT_SIDE.parse::<i64>(v).map_err(|e| format!("{text}: {e}"));
    Ok([parse(h)?, parse(w)?])
}

/// `NAME=PATH` as (Some(NAME), PATH), a bare PATH as (None, PATH): the part before the first
/// `=` is a name when it holds no path separator.
pub fn maybe_named_path(text: &str) -> Result<(Option<String>, PathBuf), String> {
    match text.split_once('=') {
        Some((name, path)) if !name.contains(['/', '\\']) => {
            if name.is_empty() || path.is_empty() {
                Err(format!("expected NAME=PATH or PATH, got {text:?}"))
            } else {
                Ok((Some(name.to_owned()), path.into()))
            }
        }
        _ if text.is_empty() => Err("expected a path".into()),
        _ => Ok((None, text.into())),
    }
}

/// `NAME=CHECKPOINT` with its name required (`localize --model`).
pub fn named_checkpoint(text: &str) -> Result<(String, PathBuf), String> {
    match maybe_named_path(text) {
        Ok((Some(name), path)) => Ok((name, path)),
        _ => Err(format!("expected NAME=CHECKPOINT (e.g. box=runs/box/best), got {text:?}")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn four_numbers_take_spaces_and_refuse_other_counts_and_words() {
        assert_eq!(four_numbers::<f64>("1, 2,3 ,4").unwrap(), [1.0, 2.0, 3.0, 4.0]);
        assert_eq!(four_numbers::<f64>("1,2,3").unwrap_err(), "expected four numbers `a,b,c,d`, got 3");
        assert_eq!(four_numbers::<f64>("1,2,x,4").unwrap_err(), "\"x\" is not a number");
        assert_eq!(four_in("0.5, 1, 0, 0.25", crate::SHARE).unwrap(), [0.5, 1.0, 0.0, 0.25]);
        assert_eq!(four_in("0.5,2,0,1", crate::SHARE).unwrap_err(), "2 is not a share in [0, 1]");
    }

    #[test]
    fn sizes_are_height_by_width_within_the_side_range() {
        assert_eq!(input_size("128x160").unwrap(), [128, 160]);
        assert_eq!(input_size("240X320").unwrap(), [240, 320]);
        assert_eq!(input_size("128").unwrap_err(), "expected HxW, got `128`");
        let err = input_size("16x160").unwrap_err();
        assert!(err.starts_with("16x160: 16 is not an input side in pixels in [32, 4096]"), "{err}");
    }

    #[test]
    fn a_name_is_what_precedes_the_first_equals_sign_unless_it_is_a_path() {
        assert_eq!(maybe_named_path("box=runs/a").unwrap(), (Some("box".into()), "runs/a".into()));
        assert_eq!(maybe_named_path("runs/a=b/c").unwrap(), (None, "runs/a=b/c".into()));
        assert_eq!(maybe_named_path("runs/a").unwrap(), (None, "runs/a".into()));
        assert!(maybe_named_path("=x").is_err() && maybe_named_path("x=").is_err());
        assert_eq!(maybe_named_path("").unwrap_err(), "expected a path");
        assert_eq!(named_checkpoint("box=runs/a/best").unwrap(), ("box".into(), "runs/a/best".into()));
        assert!(named_checkpoint("runs/a/best").is_err() && named_checkpoint("=x").is_err());
    }
}
