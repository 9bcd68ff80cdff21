//! Library errors. Every error that concerns a file names it, so a user can go straight to it.

use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The operating system refused an operation on `path` (missing file, permissions, ...).
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// `path` exists but its content is not what the format requires.
    #[error("{}: {message}", path.display())]
    Invalid { path: PathBuf, message: String },
    /// A request that cannot be satisfied, not tied to one file (bad arguments, bad manifest values).
    #[error("{0}")]
    Usage(String),
}

pub type Result<T, E = Error> = std::result::Result<T, E>;

impl Error {
    pub fn io(path: impl AsRef<Path>, source: std::io::Error) -> Self {
        Error::Io {
            path: path.as_ref().to_path_buf(),
            source,
        }
    }

    pub fn invalid(path: impl AsRef<Path>, message: impl Into<String>) -> Self {
        Error::Invalid {
            path: path.as_ref().to_path_buf(),
            message: message.into(),
        }
    }

    pub fn usage(message: impl Into<String>) -> Self {
        Error::Usage(message.into())
    }

    /// A usage error raised while working on one scan becomes an error about that scan.
    pub fn in_scan(self, scan: &Path) -> Self {
        match self {
            Error::Usage(message) => Error::Invalid {
                path: scan.to_path_buf(),
                message,
            },
            other => other,
        }
    }
}
