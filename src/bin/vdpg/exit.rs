//! Exit codes and the error type that carries one: every command returns
//! `Result<(), Failure>`, and `main` prints the error and exits with its
//! code.

/// An error with the exit code it maps to.
pub(crate) struct Failure {
    pub error: anyhow::Error,
    pub code: u8,
}

/// An unexpected failure (a bug, or the machine refused something).
pub(crate) const EXIT_FAILURE: u8 = 1;
/// Invalid input: a field file, configuration, parameters, a refused plan.
pub(crate) const EXIT_INPUT: u8 = 3;
/// An output file could not be written.
pub(crate) const EXIT_OUTPUT: u8 = 4;

/// Attaches an exit code to a result whose error `anyhow` takes (an
/// `anyhow` error, or a library's error enum).
pub(crate) trait Code<T> {
    fn code(self, code: u8) -> Result<T, Failure>;
}

impl<T, E: Into<anyhow::Error>> Code<T> for Result<T, E> {
    fn code(self, code: u8) -> Result<T, Failure> {
        self.map_err(|error| Failure {
            error: error.into(),
            code,
        })
    }
}
