//! Configuration layering shared by the meshslam binaries: built-in defaults < TOML file <
//! command-line flags. The file is parsed straight into the typed config so that errors
//! carry the file name, line, column and key; flags are applied on top by the caller.

use std::path::Path;

use serde::Serialize;
use serde::de::DeserializeOwned;

use crate::error::ConfigError;

/// Reads `path` into `T` (whose missing keys take their defaults), or `T::default()` when
/// there is no file.
pub fn load_file<T: DeserializeOwned + Default>(path: Option<&Path>) -> Result<T, ConfigError> {
    let Some(path) = path else {
        return Ok(T::default());
    };
    let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    parse_str(&text, path)
}

/// Parses TOML text into `T`; `path` only names the source in errors.
pub fn parse_str<T: DeserializeOwned>(text: &str, path: &Path) -> Result<T, ConfigError> {
    toml::from_str(text).map_err(|err| ConfigError::Parse {
        path: path.to_path_buf(),
        // toml's message names line, column and the offending key or value.
        message: err.to_string().trim_end().to_owned(),
    })
}

/// The effective configuration as TOML (what `--print-config` shows).
pub fn to_toml<T: Serialize>(config: &T) -> Result<String, ConfigError> {
    toml::to_string_pretty(config)
        .map_err(|err| ConfigError::invalid("<config>", format!("cannot be shown as TOML: {err}")))
}
