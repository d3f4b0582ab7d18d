//! The one error type of `valveless-bench`. Like the readers of `valveless-env`, every message
//! names the file (or flag), the field and the offending value, and the rule it breaks:
//! `mine.toml: scenario `heavy`: field `overrides` = 5: expected a table of preset sections`.
//!
//! Preset and scenario errors keep the [`EnvError`] of `valveless-env` (it names its own file
//! and field); controller errors keep their [`ControllerError`].

use valveless_controllers::ControllerError;
use valveless_env::EnvError;

/// Errors of suites, result files, seeds, controller lists and reproductions.
#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    /// A file or directory that cannot be read or written.
    #[error("{path}: cannot {action}: {source}")]
    Io {
        /// The path.
        path: String,
        /// What was attempted: "read", "write", "write plots".
        action: &'static str,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// A preset or scenario that does not read or check (the message names its file and field).
    #[error(transparent)]
    Env(#[from] EnvError),
    /// A controller spec that cannot be built (the message names the part at fault).
    #[error(transparent)]
    Controller(#[from] ControllerError),
    /// A controller list with no controller in it.
    #[error("controllers `{list}`: no controller given (e.g. `all` or `p,p+vl`)")]
    NoControllers {
        /// The list as given.
        list: String,
    },
    /// A seed list (`--seeds`) that breaks a rule; the command line adds the flag.
    #[error("`{part}`: {reason}")]
    Seeds {
        /// The offending part of the list (or the whole list).
        part: String,
        /// The rule it breaks.
        reason: String,
    },
    /// A suite that is neither built in nor an existing file.
    #[error("suite `{spec}`: neither a built-in suite ({builtin}) nor a file: {source}")]
    UnknownSuite {
        /// The name or path given.
        spec: String,
        /// The built-in suite names.
        builtin: String,
        /// Why the file could not be read.
        #[source]
        source: std::io::Error,
    },
    /// A required field of a suite file is absent.
    #[error("{origin}: {at}missing field `{field}`{hint}")]
    SuiteMissingField {
        /// The suite file (or built-in name).
        origin: String,
        /// "scenario `x`: ", "sweep `y`: ", "scenarios[2]: " or empty.
        at: String,
        /// The field.
        field: String,
        /// What else would do, e.g. " (or an inline `definition`)", or empty.
        hint: &'static str,
    },
    /// A field a suite file may not have.
    #[error("{origin}: {at}unknown field `{field}` (known: {known})")]
    SuiteUnknownField {
        /// The suite file (or built-in name).
        origin: String,
        /// Where in the file, as for [`BenchError::SuiteMissingField`].
        at: String,
        /// The field as written.
        field: String,
        /// The fields allowed there.
        known: String,
    },
    /// A field of a suite file with a value of the wrong type or out of its range.
    #[error("{origin}: {at}field `{field}` = {value}: {reason}")]
    SuiteInvalid {
        /// The suite file (or built-in name).
        origin: String,
        /// Where in the file, as for [`BenchError::SuiteMissingField`].
        at: String,
        /// The field (dotted within the entry).
        field: String,
        /// The value as written.
        value: String,
        /// The rule it breaks.
        reason: String,
    },
    /// A scenario file a suite names that does not read or check.
    #[error("{origin}: {at}{source}")]
    SuiteScenarioFile {
        /// The suite file (or built-in name).
        origin: String,
        /// Where in the suite, as for [`BenchError::SuiteMissingField`].
        at: String,
        /// The scenario file's own error, naming it.
        #[source]
        source: Box<EnvError>,
    },
    /// A name that is not a scenario of the suite, where only the suite's scenarios may be
    /// named.
    #[error("suite `{suite}` has no scenario `{name}` (known: {known})")]
    NoSuchScenario {
        /// The suite's name.
        suite: String,
        /// The name asked for.
        name: String,
        /// The suite's scenarios.
        known: String,
    },
    /// A spec that is neither a scenario of the suite, a built-in scenario nor a readable
    /// scenario file.
    #[error(
        "`{spec}` is not a scenario of suite `{suite}` ({known}), a built-in scenario ({builtin}) or a readable \
         scenario file{}",
        file_reason(source)
    )]
    UnknownScenario {
        /// The spec given.
        spec: String,
        /// The suite's name.
        suite: String,
        /// The suite's scenarios.
        known: String,
        /// The built-in scenarios.
        builtin: String,
        /// Why it is not a built-in or a file.
        #[source]
        source: Box<EnvError>,
    },
    /// A preset or control rate given for a suite scenario, which runs as its suite defines it.
    #[error("scenario `{name}` of suite `{suite}` runs as the suite defines it: leave {what} unset")]
    SuiteScenarioReplaced {
        /// The suite's name.
        suite: String,
        /// The scenario.
        name: String,
        /// What was given: "preset", "control_rate_hz" or both.
        what: String,
    },
    /// A results file (`valveless.results/2`) that does not parse or breaks a rule.
    #[error("{origin}: {reason}")]
    Results {
        /// The file.
        origin: String,
        /// What is wrong, naming the field (and line, for JSON syntax).
        reason: String,
    },
    /// Result files of different suites or suite versions given to one ranking.
    #[error(
        "{path}: suite {suite}, but {first} has {first_suite}: results of different suites or suite versions \
         cannot be ranked together (rerun them with this tool, v{tool})"
    )]
    MixedSuites {
        /// The file that differs.
        path: String,
        /// Its suite and version: "`robustness-v1` v1.2.0".
        suite: String,
        /// The first file.
        first: String,
        /// The first file's suite and version.
        first_suite: String,
        /// This tool's version.
        tool: &'static str,
    },
    /// A reproduction that does not exist.
    #[error("unknown reproduction `{name}` (known: {known})")]
    UnknownReproduction {
        /// The name asked for.
        name: String,
        /// The known reproductions.
        known: String,
    },
    /// A row of a reproduction whose episode stopped early.
    #[error("table {table}, {added_mass_kg} kg added: {failure}")]
    ReproductionRun {
        /// "5.2" or "5.3".
        table: &'static str,
        /// The row's added mass [kg].
        added_mass_kg: f64,
        /// Why the episode stopped.
        failure: String,
    },
    /// A recording that cannot be identified from, or a fit that failed (`valveless identify`).
    #[error("{origin}: {reason}")]
    Identify {
        /// The recording (file name) or the stage that failed.
        origin: String,
        /// What is wrong, naming the signal, sample or parameter.
        reason: String,
    },
    /// A worker thread count the pool cannot start.
    #[error("--threads {threads}: {reason}")]
    Threads {
        /// The count given.
        threads: usize,
        /// What the pool said.
        reason: String,
    },
}

impl BenchError {
    /// An [`BenchError::Io`] for `path`.
    pub fn io(path: &std::path::Path, action: &'static str, source: std::io::Error) -> Self {
        BenchError::Io {
            path: path.display().to_string(),
            action,
            source,
        }
    }
}

/// Why a spec is not a readable scenario file: the I/O error; nothing more for a name that
/// is no path (the message lists the built-ins already).
fn file_reason(source: &EnvError) -> String {
    match source {
        EnvError::UnknownName { .. } => String::new(),
        other => format!(": {other}"),
    }
}

/// Result alias of this crate.
pub type Result<T, E = BenchError> = std::result::Result<T, E>;
