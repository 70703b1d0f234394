use std::fmt;

/// Where in an input a problem was found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Location {
    /// The input as a whole.
    None,
    /// A 1-based line of a text input.
    Line(u64),
    /// A 0-based byte offset into a binary input.
    Byte(u64),
}

impl fmt::Display for Location {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Location::None => Ok(()),
            Location::Line(n) => write!(f, ": line {n}"),
            Location::Byte(n) => write!(f, ": byte {n}"),
        }
    }
}

/// Everything that can go wrong reading or writing a point cloud.
///
/// Every variant names the input (its path, or `<stdin>`); the message is one line.
#[non_exhaustive]
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The operating system refused an operation (open, read, write, rename).
    #[error("{name}: {err}")]
    Io {
        /// The input or output.
        name: String,
        /// What the system said (the source, so a closed pipe can be told apart).
        #[source]
        err: std::io::Error,
    },
    /// The content is not what the format says it must be.
    #[error("{name}{at}: {msg}")]
    Invalid {
        /// The input.
        name: String,
        /// Where the problem is.
        at: Location,
        /// What is wrong.
        msg: String,
    },
    /// A poses file (`--poses`, `--calib`) is wrong, or does not fit the scans.
    #[error("{name}{at}: {problem}")]
    Poses {
        /// The poses file.
        name: String,
        /// Where the problem is.
        at: Location,
        /// What is wrong.
        problem: crate::PoseProblem,
    },
    /// The format could not be told from the name.
    #[error(
        "{name}: cannot tell the format from the name; name it with --input-format (one of {known})"
    )]
    UnknownFormat {
        /// The input.
        name: String,
        /// The format names accepted.
        known: &'static str,
    },
}

impl Error {
    /// An [`Error::Invalid`] for `name` at `at`.
    pub fn invalid(name: &str, at: Location, msg: impl Into<String>) -> Error {
        Error::Invalid { name: name.to_owned(), at, msg: msg.into() }
    }

    /// An [`Error::Io`] for `name` (an error [`crate::AtomicFile`] already named is
    /// unwrapped, not named twice).
    pub fn io(name: &str, err: std::io::Error) -> Error {
        let named = err
            .get_ref()
            .and_then(|e| e.downcast_ref::<Error>())
            .is_some_and(|e| matches!(e, Error::Io { name: n, .. } if n == name));
        if named {
            let kind = err.kind();
            return match err.into_inner().map(|e| e.downcast::<Error>()) {
                Some(Ok(e)) => *e,
                // Not reached (checked above); keep a plain error all the same.
                _ => Error::Io { name: name.to_owned(), err: kind.into() },
            };
        }
        Error::Io { name: name.to_owned(), err }
    }
}

/// The result of an rmap-io operation.
pub type Result<T, E = Error> = std::result::Result<T, E>;
