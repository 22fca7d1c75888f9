//! Exit-code policy: every error is bad input (exit 2) unless wrapped in [`Internal`] (exit 1).

use std::fmt;

/// Marks an error as internal (a bug or an environment failure, not the user's input): exit 1.
#[derive(Debug)]
pub struct Internal(pub String);

impl fmt::Display for Internal {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "internal error: {}", self.0)
    }
}

impl std::error::Error for Internal {}

/// The exit code for an error returned by a command.
pub fn code_for(e: &anyhow::Error) -> u8 {
    if e.chain().any(|c| c.downcast_ref::<Internal>().is_some()) {
        1
    } else {
        2
    }
}
