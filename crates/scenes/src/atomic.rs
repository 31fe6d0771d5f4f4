//! Atomic writes (see the `atomic` crate: temporary file + rename, with the clean-up of
//! killed writers' temporary files), with this crate's errors.

use std::io::Write;
use std::path::Path;

use crate::error::{Result, ScenesError};

/// Writes `path` atomically with `fill`; on any error the target is left untouched.
pub fn write_atomic<F>(path: &Path, fill: F) -> Result<()>
where
    F: FnOnce(&mut dyn Write) -> std::io::Result<()>,
{
    atomic::write_atomic(path, fill).map_err(|e| ScenesError::io(path, e))
}

/// Writes bytes atomically.
pub fn write_bytes_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    atomic::write_bytes(path, bytes).map_err(|e| ScenesError::io(path, e))
}
