//! The `tdsearch` command line: the numerical pipeline (`eigen`, `describe`, `noise`, `eval`)
//! and the retrieval service (`serve`, `worker`, `ingest`, `similar`, `reindex`).
//!
//! Every subcommand lives in its own module under `cmd/` with an `Args` struct and a
//! `run(args) -> anyhow::Result<()>`. Exit codes: 0 success; 1 the command could not run (the
//! error is printed with its cause chain); 2 a usage error (clap); 3 the command ran to the end
//! but part of the work failed ([`cmd::Incomplete`]: `ingest` with rejected files or failed
//! jobs).

use std::process::ExitCode;

use clap::{Parser, Subcommand};

mod cmd;

/// Temperature Distribution shape descriptors and similar-shape retrieval.
#[derive(Debug, Parser)]
#[command(name = "tdsearch", version, about, propagate_version = true)]
pub(crate) struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// The k smallest eigenpairs of the cotangent Laplace-Beltrami pencil of a mesh.
    Eigen(cmd::eigen::Args),
    /// Compute a shape descriptor of a mesh (by default the service's default descriptor).
    Describe(cmd::describe::Args),
    /// Perturb a mesh's vertices with the paper's anisotropic Gaussian noise.
    Noise(cmd::noise::Args),
    /// Evaluate retrieval quality of descriptors on a labelled dataset (failures count as misses).
    Eval(cmd::eval::Args),
    /// Run the HTTP retrieval service.
    Serve(cmd::serve::Args),
    /// Compute descriptors for a service whose jobs go through NATS JetStream (on any host).
    Worker(cmd::worker::Args),
    /// Bulk-load meshes into the store, computing their descriptors.
    Ingest(cmd::ingest::Args),
    /// The k nearest stored shapes of a stored shape.
    Similar(cmd::similar::Args),
    /// Recompute every stored shape's descriptor with the configured parameters.
    Reindex(cmd::reindex::Args),
    /// A new data directory from a snapshot of a running service (`POST /v1/snapshots`).
    Restore(cmd::restore::Args),
    /// Every shape (record, descriptors, mesh) as JSON lines.
    Export(cmd::export::ExportArgs),
    /// Shapes from `tdsearch export` JSON lines into a data directory.
    Import(cmd::export::ImportArgs),
    /// Print the shell completion script (bash, zsh, fish, elvish, powershell).
    Completions(cmd::completions::Args),
    /// Print the OpenAPI 3.1 document of the HTTP API (what `GET /v1/openapi.json` serves).
    Openapi(cmd::openapi::Args),
    /// One descriptor in a child process of `tdsearch worker` (mesh on stdin, answer on stdout).
    #[command(hide = true, name = "__compute-job")]
    ComputeJob(cmd::compute_job::Args),
    /// Fill a data directory with synthetic ready shapes (for load tests and benchmarks).
    #[command(hide = true)]
    Seed(cmd::seed::Args),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Eigen(a) => cmd::eigen::run(a),
        Command::Describe(a) => cmd::describe::run(a),
        Command::Noise(a) => cmd::noise::run(a),
        Command::Eval(a) => cmd::eval::run(a),
        Command::Serve(a) => cmd::serve::run(a),
        Command::Worker(a) => cmd::worker::run(a),
        Command::Ingest(a) => cmd::ingest::run(a),
        Command::Similar(a) => cmd::similar::run(a),
        Command::Reindex(a) => cmd::reindex::run(a),
        Command::Restore(a) => cmd::restore::run(a),
        Command::Export(a) => cmd::export::export(a),
        Command::Import(a) => cmd::export::import(a),
        Command::Completions(a) => cmd::completions::run(a),
        Command::Openapi(a) => cmd::openapi::run(a),
        Command::Seed(a) => cmd::seed::run(a),
        Command::ComputeJob(a) => cmd::compute_job::run(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            if let Some(io) = err.downcast_ref::<std::io::Error>() {
                if io.kind() == std::io::ErrorKind::BrokenPipe {
                    return ExitCode::SUCCESS;
                }
            }
            eprintln!("tdsearch: {err:#}");
            if err.downcast_ref::<cmd::Incomplete>().is_some() {
                ExitCode::from(3)
            } else {
                ExitCode::FAILURE
            }
        }
    }
}
