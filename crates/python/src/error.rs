//! `fluidmas.FluidmasError` and the panic guard of every entry point.
//!
//! Every error of the engine reaches Python as a `FluidmasError` (a `ValueError`) whose message
//! is the one the CLI prints for the same input. Every function and method runs inside
//! [`guarded`], so that a Rust panic (a bug) becomes a `FluidmasError` too, never an abort or a
//! `PanicException` crossing into Python.

use std::fmt::Display;
use std::panic::{AssertUnwindSafe, catch_unwind};

use pyo3::prelude::*;

pyo3::create_exception!(
    fluidmas,
    FluidmasError,
    pyo3::exceptions::PyValueError,
    "An input fluidmas refuses, or a run that failed; the message is the CLI's for the same input."
);

/// `error` as a `FluidmasError`, with the message the CLI prints (the error and its causes).
pub fn fail(error: impl Display) -> PyErr {
    FluidmasError::new_err(error.to_string())
}

/// `body`, with a panic inside it turned into a `FluidmasError` naming it a bug.
pub fn guarded<T>(body: impl FnOnce() -> PyResult<T>) -> PyResult<T> {
    catch_unwind(AssertUnwindSafe(body)).unwrap_or_else(|payload| {
        let what = payload
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| payload.downcast_ref::<String>().cloned())
            .unwrap_or_else(|| "no message".into());
        Err(FluidmasError::new_err(format!("internal error (a bug in fluidmas, please report it): {what}")))
    })
}
