//! Values a user names from a fixed list (a scene layout, a normal weighting): one table per
//! type serves parsing, printing, messages and the front ends' lists of choices, so the CLI's
//! `--help`, its parser and the Python package's string arguments cannot disagree.

use std::fmt;

/// A value named from a fixed list. Implementors get [`std::str::FromStr`] and
/// [`std::fmt::Display`] from [`parse_choice`] and [`Choice::name`], in one line:
/// [`choice_text!`](crate::choice_text).
pub trait Choice: Copy + PartialEq + Sized + 'static {
    /// What a value is, for messages ("scene format").
    const WHAT: &'static str;
    /// Every value: its name, what it means (for `--help`), and itself, in the order lists
    /// show them.
    const CHOICES: &'static [(&'static str, &'static str, Self)];

    /// The name [`parse_choice`] reads.
    fn name(self) -> &'static str {
        Self::CHOICES.iter().find(|(_, _, v)| *v == self).map_or("?", |(name, _, _)| name)
    }
}

/// A name that is none of a type's [`Choice::CHOICES`].
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown {what} {given:?}; expected one of {}", .names.join(", "))]
pub struct UnknownChoice {
    pub given: String,
    pub what: &'static str,
    pub names: Vec<&'static str>,
}

/// The value named `text` (exactly, surrounding spaces allowed).
pub fn parse_choice<T: Choice>(text: &str) -> Result<T, UnknownChoice> {
    T::CHOICES.iter().find(|(name, _, _)| *name == text.trim()).map(|(_, _, v)| *v).ok_or_else(|| {
        UnknownChoice {
            given: text.to_owned(),
            what: T::WHAT,
            names: T::CHOICES.iter().map(|(name, _, _)| *name).collect(),
        }
    })
}

/// Writes a choice's name: the body of its [`fmt::Display`].
pub fn write_choice<T: Choice>(value: T, f: &mut fmt::Formatter<'_>) -> fmt::Result {
    f.write_str(value.name())
}

/// Implements [`std::str::FromStr`] (by [`parse_choice`]) and [`std::fmt::Display`] (by
/// [`write_choice`]) for a [`Choice`]: the two impls every choice type has.
#[macro_export]
macro_rules! choice_text {
    ($type:ty) => {
        impl ::std::str::FromStr for $type {
            type Err = $crate::UnknownChoice;

            fn from_str(text: &str) -> ::std::result::Result<Self, Self::Err> {
                $crate::parse_choice(text)
            }
        }

        impl ::std::fmt::Display for $type {
            fn fmt(&self, f: &mut ::std::fmt::Formatter<'_>) -> ::std::fmt::Result {
                $crate::write_choice(*self, f)
            }
        }
    };
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, Clone, Copy, PartialEq)]
    enum Colour {
        Red,
        Green,
    }

    impl Choice for Colour {
        const WHAT: &'static str = "colour";
        const CHOICES: &'static [(&'static str, &'static str, Self)] =
            &[("red", "warm", Self::Red), ("green", "", Self::Green)];
    }

    #[test]
    fn names_round_trip_and_unknown_names_list_the_choices() {
        for &(name, _, value) in Colour::CHOICES {
            assert_eq!(parse_choice::<Colour>(name), Ok(value));
            assert_eq!(value.name(), name);
        }
        assert_eq!(parse_choice::<Colour>(" green "), Ok(Colour::Green));
        let e = parse_choice::<Colour>("Red").unwrap_err();
        assert_eq!(e.to_string(), r#"unknown colour "Red"; expected one of red, green"#);
    }
}
