//! `tdsearch __compute-job` (hidden): the child process in which `tdsearch worker` computes one
//! descriptor (`tdsearch_engine::isolate`), so a crash of the numerical code is the job's, not
//! the worker's.

/// Arguments of `tdsearch __compute-job`.
#[derive(Debug, clap::Args)]
pub(crate) struct Args {
    /// The descriptor id the job names.
    descriptor_id: String,
    /// Largest mesh file (bytes).
    #[arg(long)]
    max_bytes: usize,
    /// Largest vertex count.
    #[arg(long)]
    max_vertices: usize,
    /// Largest face count.
    #[arg(long)]
    max_faces: usize,
    /// Abort at once (the fault tests' poison hook).
    #[arg(long, hide = true)]
    abort: bool,
}

// By value: `main` dispatches every subcommand as `run(Args)`.
#[allow(clippy::needless_pass_by_value)]
pub(crate) fn run(args: Args) -> anyhow::Result<()> {
    let limits = tdsearch_mesh::Limits {
        max_bytes: args.max_bytes,
        max_vertices: args.max_vertices,
        max_faces: args.max_faces,
    };
    let code = tdsearch_engine::isolate::child_main(&args.descriptor_id, limits, args.abort);
    std::process::exit(code);
}
