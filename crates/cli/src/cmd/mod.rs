//! One module per subcommand.

pub(crate) mod completions;
pub(crate) mod compute_job;
pub(crate) mod describe;
pub(crate) mod eigen;
pub(crate) mod eval;
pub(crate) mod export;
pub(crate) mod ingest;
pub(crate) mod noise;
pub(crate) mod openapi;
pub(crate) mod reindex;
pub(crate) mod remote;
pub(crate) mod restore;
pub(crate) mod seed;
pub(crate) mod serve;
pub(crate) mod similar;
pub(crate) mod worker;

/// A command that ran to the end but did not do everything it was asked (some files rejected,
/// some jobs failed): `main` prints it and exits 3, so scripts can tell it from success (0), a
/// usage error (2, clap's) and a command that could not run (1).
#[derive(Debug)]
pub(crate) struct Incomplete(pub(crate) String);

impl std::fmt::Display for Incomplete {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for Incomplete {}
