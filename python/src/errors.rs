//! Rust errors as Python exceptions: one Python class per variant family of [`EnvError`] and
//! of the controllers' error, the Rust message unchanged (it names the file or controller, the
//! field and the value), and no panic across the boundary. Each class derives from the built-in
//! exception that the same error raised before it had a class of its own, so `except
//! ValueError` / `except RuntimeError` keep catching it.
//!
//! | `EnvError` | Python |
//! |---|---|
//! | `Io` (file not found) | `FileNotFoundError` (`errno` set) |
//! | `Io` (other) | `OSError` |
//! | `Syntax`, `MissingField`, `UnknownField`, `WrongUnit`, `InvalidValue` | `valveless.ConfigError(ValueError)` |
//! | `UnknownName` (preset, scenario) | `valveless.UnknownNameError(ConfigError)` |
//! | `InvalidInput` (actions, seeds, sizes) | `valveless.InvalidInputError(ValueError)` |
//! | `InvalidInput` of `step` (episode over) | `valveless.ResetNeeded(RuntimeError)` |
//! | `ControllerError` (any: unknown name, invalid configuration, unreadable policy) | `valveless.ControllerError(ValueError)` |
//! | a controller that panics or answers a non-finite command in `act` | `valveless.ControllerFailure(RuntimeError)` |
//! | a panic inside the Rust core | `RuntimeError` |

use std::panic::{AssertUnwindSafe, catch_unwind};

use pyo3::create_exception;
use pyo3::exceptions::{PyFileNotFoundError, PyOSError, PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use valveless_controllers::ControllerError as RustControllerError;
use valveless_env::EnvError;

create_exception!(
    valveless._core,
    ConfigError,
    PyValueError,
    "A scenario, preset or task option is invalid: a file that does not parse, a missing or \
     unknown field, a wrong unit or an out-of-range value. The message names the origin, the \
     field and the value."
);
create_exception!(
    valveless._core,
    UnknownNameError,
    ConfigError,
    "A preset or scenario name that is not built in; the message lists the built-in names."
);
create_exception!(
    valveless._core,
    InvalidInputError,
    PyValueError,
    "A runtime input that cannot be used: an action of the wrong size or with NaN/inf entries, \
     a seed list of the wrong length, a bad thread count."
);
create_exception!(
    valveless._core,
    ResetNeeded,
    PyRuntimeError,
    "`step` was called on an episode that has ended (terminated or truncated): call `reset` first."
);

create_exception!(
    valveless._core,
    ControllerError,
    PyValueError,
    "A controller that cannot be built: an unknown name, a part named twice in a composite, a \
     configuration that is not JSON, has unknown fields or a value out of range, or a policy \
     export that cannot be read. The message names the controller, the field and the value."
);
create_exception!(
    valveless._core,
    ControllerFailure,
    PyRuntimeError,
    "A controller failed while acting: its update panicked or answered a non-finite command. \
     The message names the controller; its state is unreliable, so `reset` it (and the env)."
);

/// Converts a controller crate error into [`ControllerError`], the Rust message unchanged.
pub fn controller_to_py(error: RustControllerError) -> PyErr {
    ControllerError::new_err(error.to_string())
}

/// Converts an [`EnvError`] into the Python exception of its variant (module table).
pub fn to_py(error: EnvError) -> PyErr {
    let message = error.to_string();
    match &error {
        EnvError::Io { source, .. } => {
            // (errno, message): `str(e)` is "[Errno 2] <path>: cannot read: …".
            let errno = source.raw_os_error().unwrap_or(0);
            if source.kind() == std::io::ErrorKind::NotFound {
                PyFileNotFoundError::new_err((errno, message))
            } else {
                PyOSError::new_err((errno, message))
            }
        }
        EnvError::Syntax { .. }
        | EnvError::MissingField { .. }
        | EnvError::UnknownField { .. }
        | EnvError::WrongUnit { .. }
        | EnvError::InvalidValue { .. } => ConfigError::new_err(message),
        EnvError::UnknownName { .. } => UnknownNameError::new_err(message),
        EnvError::InvalidInput { field: "step", .. } => ResetNeeded::new_err(message),
        EnvError::InvalidInput { .. } => InvalidInputError::new_err(message),
    }
}

/// Runs `f`, turning an [`EnvError`] into its Python exception and a panic into `RuntimeError`
/// (a pyo3 `PanicException` derives from `BaseException`, which `except Exception` misses).
pub fn guard<T>(f: impl FnOnce() -> Result<T, EnvError>) -> PyResult<T> {
    match catch_unwind(AssertUnwindSafe(f)) {
        Ok(result) => result.map_err(to_py),
        Err(payload) => Err(panic_error(payload)),
    }
}

/// The message of a panic payload.
pub fn panic_message(payload: &(dyn std::any::Any + Send)) -> String {
    payload
        .downcast_ref::<&str>()
        .map(|s| (*s).to_owned())
        .or_else(|| payload.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "unknown panic payload".to_owned())
}

/// Like [`guard`] for code that already returns a [`PyResult`].
pub fn guard_py<T>(f: impl FnOnce() -> PyResult<T>) -> PyResult<T> {
    catch_unwind(AssertUnwindSafe(f)).unwrap_or_else(|payload| Err(panic_error(payload)))
}

fn panic_error(payload: Box<dyn std::any::Any + Send>) -> PyErr {
    let what = panic_message(payload.as_ref());
    PyRuntimeError::new_err(format!(
        "internal error in the valveless Rust core (please report it): {what}"
    ))
}
