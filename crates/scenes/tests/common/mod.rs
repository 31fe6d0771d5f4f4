//! Helpers shared by the reader tests.

use std::path::Path;

use scenes::ScenesError;

/// The error's message, asserting that it names `file` (and `file:line` when given).
pub fn message_naming(err: ScenesError, file: &Path, line: Option<usize>) -> String {
    let msg = err.to_string();
    let want = match line {
        Some(l) => format!("{}:{l}:", file.display()),
        None => file.display().to_string(),
    };
    assert!(msg.contains(&want), "`{msg}` does not name `{want}`");
    msg
}
