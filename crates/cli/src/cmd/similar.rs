//! `tdsearch similar`: the k nearest stored shapes of a stored shape, from the data directory
//! or, with `--server URL`, from a running service.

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
    #[arg(long, value_name = "DIR", conflicts_with = "server")]
    data: Option<PathBuf>,
    /// Ask the running service at this URL (`http://host:port`) instead of opening a data
    /// directory.
    #[arg(long, value_name = "URL")]
    server: Option<String>,
    /// API key for `--server` (needed when the service keys its reads); default: the
    /// `TDSEARCH_API_KEY` variable.
    #[arg(long, value_name = "KEY", env = "TDSEARCH_API_KEY", hide_env_values = true)]
    api_key: Option<String>,
    /// Configuration file (as for `tdsearch serve`).
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Print JSON instead of a table.
    #[arg(long)]
    json: bool,
}

pub(crate) fn run(args: Args) -> anyhow::Result<()> {
    init_tracing("warn");
    if args.k == 0 {
        anyhow::bail!("-k must be at least 1");
    }
    let id: tdsearch_store::ShapeId =
        args.id.parse().map_err(|_| anyhow::anyhow!("`{}` is not a shape id", args.id))?;
    if let Some(url) = &args.server {
        let remote = super::remote::Remote::connect(url, args.api_key.clone())?;
        let v = remote.get(&format!("/v1/shapes/{id}/similar?k={}", args.k))?;
        let out: tdsearch_server::SimilarResponse =
            serde_json::from_value(v).map_err(|e| anyhow::anyhow!("reading the answer: {e}"))?;
        if args.json {
            println!("{}", serde_json::to_string_pretty(&out)?);
        } else {
            let hits: Vec<Row<'_>> = out
                .hits
                .iter()
                .map(|h| (h.id.as_str(), h.distance, h.label.as_deref(), h.name.as_deref()))
                .collect();
            print_table(&args.id, &out.descriptor_id, &hits);
        }
        return Ok(());
    }
    let config = load_config(args.config.as_deref(), args.data.as_deref())?;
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
    let ids: Vec<String> = hits.iter().map(|h| h.id.to_string()).collect();
    let rows: Vec<Row<'_>> = hits
        .iter()
        .zip(&ids)
        .map(|(h, id)| (id.as_str(), h.distance, h.label.as_deref(), h.name.as_deref()))
        .collect();
    print_table(&args.id, &descriptor_id, &rows);
    Ok(())
}

/// One printed neighbour: id, distance, label, name.
type Row<'a> = (&'a str, f32, Option<&'a str>, Option<&'a str>);

fn print_table(query: &str, descriptor_id: &str, hits: &[Row<'_>]) {
    println!("neighbours of {query} ({descriptor_id}):");
    println!("{:>4}  {:<32}  {:>12}  {:<16}  name", "rank", "id", "distance", "label");
    for (i, (id, distance, label, name)) in hits.iter().enumerate() {
        println!(
            "{:>4}  {:<32}  {:>12.6}  {:<16}  {}",
            i + 1,
            id,
            distance,
            label.unwrap_or("-"),
            name.unwrap_or("-")
        );
    }
}
