//! The one error type of `valveless-env`. Every message names the file (or origin), the field
//! and the offending value, so a user can fix the input without reading the code.

/// Errors of the plant, its parameter files and its scenarios.
#[derive(Debug, thiserror::Error)]
pub enum EnvError {
    /// A file could not be read.
    #[error("{path}: cannot read: {source}")]
    Io {
        /// The path.
        path: String,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// The text is not valid TOML.
    #[error("{origin}: not valid TOML: {message}")]
    Syntax {
        /// File name or other origin of the text.
        origin: String,
        /// What the parser said.
        message: String,
    },
    /// A required field is absent.
    #[error("{origin}: missing field `{field}`")]
    MissingField {
        /// File name or other origin.
        origin: String,
        /// Dotted path of the field.
        field: String,
    },
    /// A field that the schema does not know.
    #[error("{origin}: unknown field `{field}`{hint}")]
    UnknownField {
        /// File name or other origin.
        origin: String,
        /// Dotted path of the field.
        field: String,
        /// ", did you mean …?" or empty.
        hint: String,
    },
    /// A quantity given in a unit of the wrong dimension or an unknown unit.
    #[error("{origin}: field `{field}`: unit `{unit}` is not accepted (expected one of: {expected})")]
    WrongUnit {
        /// File name or other origin.
        origin: String,
        /// Dotted path of the field.
        field: String,
        /// The unit given.
        unit: String,
        /// The accepted units.
        expected: String,
    },
    /// A value out of its physical range, non-finite or of the wrong type.
    #[error("{origin}: field `{field}` = {value}: {reason}")]
    InvalidValue {
        /// File name or other origin.
        origin: String,
        /// Dotted path of the field.
        field: String,
        /// The value as written.
        value: String,
        /// Why it is rejected.
        reason: String,
    },
    /// A preset or scenario name that is not built in.
    #[error("unknown {kind} `{name}` (built in: {available})")]
    UnknownName {
        /// "preset" or "scenario".
        kind: &'static str,
        /// The name asked for.
        name: String,
        /// Comma-separated built-in names.
        available: String,
    },
    /// A command or other runtime input that is not usable (e.g. non-finite).
    #[error("invalid input `{field}` = {value}: {reason}")]
    InvalidInput {
        /// Which input.
        field: &'static str,
        /// The value.
        value: f64,
        /// Why it is rejected.
        reason: &'static str,
    },
}

/// Result alias of this crate.
pub type Result<T, E = EnvError> = std::result::Result<T, E>;
