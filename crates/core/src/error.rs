//! The error type for bad input at the core's trait boundaries.

/// Bad input: every message names the key and says what to fix.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Error {
    /// A parameter is out of its admissible range.
    #[error("`{key}` = {value}: {fix}")]
    InvalidParameter { key: String, value: String, fix: String },
    /// A vector has the wrong length.
    #[error("`{key}` has {got} entries, expected {expected}")]
    Dimension { key: String, expected: usize, got: usize },
    /// A value is NaN or infinite.
    #[error("`{key}` must be finite, got {value}")]
    NonFinite { key: String, value: f64 },
    /// The combination (plant, controller, state) is not one this construction applies to.
    #[error("{0}")]
    NotApplicable(String),
}

impl Error {
    pub fn invalid(key: impl Into<String>, value: impl ToString, fix: impl Into<String>) -> Self {
        Error::InvalidParameter { key: key.into(), value: value.to_string(), fix: fix.into() }
    }
}

/// Checks that `value` is finite and strictly positive (masses, lengths, gains).
pub fn require_positive(key: &str, value: f64) -> Result<(), Error> {
    require_finite(key, value)?;
    if value > 0.0 { Ok(()) } else { Err(Error::invalid(key, value, "must be positive")) }
}

/// Checks that `value` is finite.
pub fn require_finite(key: &str, value: f64) -> Result<(), Error> {
    if value.is_finite() { Ok(()) } else { Err(Error::NonFinite { key: key.into(), value }) }
}

/// Checks a vector's length and that every entry is finite.
pub fn require_vector(key: &str, v: &[f64], expected: usize) -> Result<(), Error> {
    if v.len() != expected {
        return Err(Error::Dimension { key: key.into(), expected, got: v.len() });
    }
    for (i, &x) in v.iter().enumerate() {
        require_finite(&format!("{key}[{i}]"), x)?;
    }
    Ok(())
}
