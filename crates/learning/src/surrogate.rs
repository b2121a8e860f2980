//! The learned steady-state surrogate (work in progress).
