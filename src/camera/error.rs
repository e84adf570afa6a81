use std::path::PathBuf;

/// Why a calibration could not be used. Every variant names the file, so a
/// user with thousands of frames can find the one that is broken.
#[derive(Debug, thiserror::Error)]
pub enum CalibError {
    #[error("{path}: cannot read: {err}")]
    Io {
        path: PathBuf,
        // Not a `source`: the message already carries it, and error chains
        // would print it twice.
        err: std::io::Error,
    },
    #[error("{path}, line {line}: {what}")]
    Parse { path: PathBuf, line: usize, what: String },
    #[error("{path}: {what}")]
    Invalid { path: PathBuf, what: String },
    /// An image that does not fit its calibration (named in `what`).
    #[error("{image}: {what}")]
    Image { image: PathBuf, what: String },
}

impl CalibError {
    pub(crate) fn invalid(path: &std::path::Path, what: impl Into<String>) -> Self {
        CalibError::Invalid { path: path.to_path_buf(), what: what.into() }
    }

    pub(crate) fn parse(path: &std::path::Path, line: usize, what: impl Into<String>) -> Self {
        CalibError::Parse { path: path.to_path_buf(), line, what: what.into() }
    }

    pub(crate) fn image(image: &std::path::Path, what: impl Into<String>) -> Self {
        CalibError::Image { image: image.to_path_buf(), what: what.into() }
    }

    pub(crate) fn io(path: &std::path::Path, source: std::io::Error) -> Self {
        CalibError::Io { path: path.to_path_buf(), err: source }
    }
}

/// A JSON parse error's message without serde_json's "at line L column C"
/// suffix, for messages that give the position themselves.
pub(crate) fn json_error_message(e: &serde_json::Error) -> String {
    let text = e.to_string();
    let suffix = format!(" at line {} column {}", e.line(), e.column());
    let text = text.strip_suffix(&suffix).unwrap_or(&text);
    format!("{text} (column {})", e.column())
}
