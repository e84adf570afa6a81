//! GPU core.
