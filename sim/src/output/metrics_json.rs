//! `metrics.json`: whatever the command measured, as pretty JSON.

use std::path::Path;

use super::OutputError;

/// Writes any serialisable report as pretty JSON.
///
/// # Errors
/// When serialisation or the write fails.
pub fn write_json(path: &Path, value: &impl serde::Serialize) -> Result<(), OutputError> {
    let text = serde_json::to_string_pretty(value).map_err(|e| OutputError::io(path, &e))?;
    std::fs::write(path, text + "\n").map_err(|e| OutputError::io(path, &e))
}
