//! Error types shared by the library.

use std::path::PathBuf;

/// Result with the library's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Everything that can go wrong in lidarflow.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A pipeline file or `--set` override is wrong; names the place and key.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// A node failed on a frame.
    #[error("node '{node}' failed on frame {seq}: {source}")]
    Node {
        /// The node id from the pipeline.
        node: String,
        /// The frame's sequence number (`None` when failing outside a frame, e.g. in `finish`).
        seq: SeqLabel,
        /// What went wrong.
        #[source]
        source: Box<Error>,
    },
    /// Input data could not be decoded.
    #[error("{0}")]
    Decode(String),
    /// An I/O error on a named file.
    #[error("{path}: {source}")]
    File {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// Any other error, with its message.
    #[error("{0}")]
    Other(String),
}

impl Error {
    /// A free-form error.
    pub fn msg(message: impl Into<String>) -> Self {
        Error::Other(message.into())
    }

    /// An error about a file.
    pub fn file(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Error::File {
            path: path.into(),
            source,
        }
    }
}

/// A frame sequence number in an error, or the phase it happened in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SeqLabel {
    /// While processing the frame with this sequence number.
    Frame(u64),
    /// While finishing (flushing outputs) after the last frame.
    Finish,
    /// While producing the next frame (sources).
    Next,
}

impl std::fmt::Display for SeqLabel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            SeqLabel::Frame(s) => write!(f, "{s}"),
            SeqLabel::Finish => write!(f, "<finish>"),
            SeqLabel::Next => write!(f, "<next>"),
        }
    }
}

/// A mistake in a pipeline description, located in its file.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{origin}{}: {}{message}", line.map(|l| format!(":{l}")).unwrap_or_default(), key.as_ref().map(|k| format!("`{k}`: ")).unwrap_or_default())]
pub struct ConfigError {
    /// The file (or `--set` / `<code>` for other origins).
    pub origin: String,
    /// 1-based line, when known.
    pub line: Option<usize>,
    /// Dotted key path (`sink.path`, `pipeline.queue`), when the error concerns a key.
    pub key: Option<String>,
    /// What is wrong.
    pub message: String,
}
