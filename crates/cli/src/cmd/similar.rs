//! `tdsearch similar`: the k nearest stored shapes of a stored shape, from the data directory.

use std::path::PathBuf;

use tdsearch_engine::Engine;

use super::serve::{init_tracing, load_config};

/// Arguments of `tdsearch similar`.
#[derive(Debug, clap::Args)]
pub(crate) struct Args {
    /// Shape id (32 hex digits).
    id: String,
    /// Number of neighbours.
    #[arg(short, long, default_value_t = 10)]
    k: usize,
    /// Data directory (overrides `store.data_dir`). The service must not be running on it.
    #[arg(long, value_name = "DIR")]
    data: Option<PathBuf>,
    /// Configuration file (as for `tdsearch serve`).
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Print JSON instead of a table.
    #[arg(long)]
    json: bool,
}

pub(crate) fn run(args: Args) -> anyhow::Result<()> {
    init_tracing("warn");
    let config = load_config(args.config.as_deref(), args.data.as_deref())?;
    if args.k == 0 {
        anyhow::bail!("-k must be at least 1");
    }
    let id = args.id.parse().map_err(|_| anyhow::anyhow!("`{}` is not a shape id", args.id))?;
    // One query: the exact scan answers it (building a graph would cost more than the scan).
    let mut opts = config.engine_options()?;
    opts.ann.min_vectors = 0;
    let engine = Engine::open(&opts)?;
    let (descriptor_id, hits) = engine.similar(id, args.k)?;
    if args.json {
        let out = tdsearch_server::SimilarResponse {
            query: Some(args.id),
            descriptor_id,
            k: args.k,
            hits: hits.into_iter().map(Into::into).collect(),
            search: tdsearch_engine::SearchPath::Exact.as_str().to_string(),
            descriptor: None,
        };
        println!("{}", serde_json::to_string_pretty(&out)?);
        return Ok(());
    }
    println!("neighbours of {} ({descriptor_id}):", args.id);
    println!("{:>4}  {:<32}  {:>12}  {:<16}  name", "rank", "id", "distance", "label");
    for (i, h) in hits.iter().enumerate() {
        println!(
            "{:>4}  {:<32}  {:>12.6}  {:<16}  {}",
            i + 1,
            h.id,
            h.distance,
            h.label.as_deref().unwrap_or("-"),
            h.name.as_deref().unwrap_or("-")
        );
    }
    Ok(())
}
