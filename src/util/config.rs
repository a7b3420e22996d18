//! Loading the data files drivebench is driven by (vehicles, cost tables,
//! scenarios, calibrations): TOML through serde, with errors that name the
//! file and the key.

use std::path::{Path, PathBuf};

/// A data file that could not be read, parsed or validated.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read at all.
    #[error("{file}: cannot read: {source}")]
    Io {
        file: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// TOML syntax, an unknown key, a missing key or a value of the wrong type.
    #[error("{file}: {message}")]
    Parse { file: PathBuf, message: String },
    /// The file parsed but a value is not acceptable (negative mass, ...).
    #[error("{file}: key `{key}`: {message}")]
    Invalid {
        file: PathBuf,
        key: String,
        message: String,
    },
}

impl ConfigError {
    /// An invalid value at `key` in `file`.
    pub fn invalid(file: &Path, key: impl Into<String>, message: impl Into<String>) -> Self {
        ConfigError::Invalid {
            file: file.to_path_buf(),
            key: key.into(),
            message: message.into(),
        }
    }
}

/// Reads a whole file, naming it on failure.
pub fn read_text(file: &Path) -> Result<String, ConfigError> {
    std::fs::read_to_string(file).map_err(|source| ConfigError::Io {
        file: file.to_path_buf(),
        source,
    })
}

/// Parses TOML text into `T`; `file` only labels errors. serde's message
/// already names the key and line (`missing field `x``, `unknown field`).
pub fn parse_toml<T: serde::de::DeserializeOwned>(
    text: &str,
    file: &Path,
) -> Result<T, ConfigError> {
    toml::from_str(text).map_err(|e| ConfigError::Parse {
        file: file.to_path_buf(),
        message: e.to_string().trim_end().to_string(),
    })
}

/// Checks that a parameter is finite and strictly positive.
pub fn require_positive(file: &Path, key: &str, value: f64) -> Result<(), ConfigError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(ConfigError::invalid(
            file,
            key,
            format!("must be a finite number > 0, got {value}"),
        ))
    }
}

/// Checks that a parameter is finite and not negative.
pub fn require_non_negative(file: &Path, key: &str, value: f64) -> Result<(), ConfigError> {
    if value.is_finite() && value >= 0.0 {
        Ok(())
    } else {
        Err(ConfigError::invalid(
            file,
            key,
            format!("must be a finite number >= 0, got {value}"),
        ))
    }
}
