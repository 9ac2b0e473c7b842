//! `tdsearch serve`: the HTTP retrieval service.

use std::io::{Read as _, Write as _};
use std::net::{SocketAddr, TcpStream};
use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::Context as _;
use tdsearch_server::{Application, Config};

/// Arguments of `tdsearch serve`.
#[derive(Debug, clap::Args)]
pub(crate) struct Args {
    /// Configuration file (TOML) layered over the embedded defaults; `TDSEARCH__SECTION__KEY`
    /// environment variables override it.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Listen address (overrides `server.listen`); port 0 picks a free port.
    #[arg(long, value_name = "ADDR")]
    listen: Option<SocketAddr>,
    /// Data directory (overrides `store.data_dir`).
    #[arg(long, value_name = "DIR")]
    data: Option<PathBuf>,
    /// Worker threads (overrides `workers.count`).
    #[arg(long, value_name = "N")]
    workers: Option<usize>,
    /// NATS JetStream server(s) carrying the jobs, comma-separated `nats://HOST:4222`
    /// (overrides `queue.url`): `tdsearch worker` processes on any host compute them.
    #[arg(long, value_name = "URL")]
    queue: Option<String>,
    /// Run as a read replica of the primary whose feed is on these NATS server(s),
    /// comma-separated (overrides `queue.follow`): every read is answered from this data
    /// directory, every write with 421.
    #[arg(long, value_name = "URL", conflicts_with = "queue")]
    follow: Option<String>,
    /// The primary's URL as clients reach it, named in a replica's 421 answers (overrides
    /// `queue.primary_url`).
    #[arg(long, value_name = "URL")]
    primary_url: Option<String>,
    /// Print the effective configuration as TOML and exit.
    #[arg(long)]
    print_config: bool,
    /// Check that a service answers `GET /healthz` at the configured (or `--listen`) address,
    /// exit 0 if it does and 1 otherwise (the Docker HEALTHCHECK).
    #[arg(long)]
    healthcheck: bool,
}

/// Loads the layered configuration shared by `serve`, `ingest`, `similar` and `reindex`.
pub(crate) fn load_config(file: Option<&Path>, data: Option<&Path>) -> anyhow::Result<Config> {
    let mut config = Config::load(file, std::env::vars())?;
    if let Some(d) = data {
        config.store.data_dir = d.to_path_buf();
    }
    Ok(config)
}

/// Logs to stderr; `RUST_LOG` filters (default `info`), `TDSEARCH_LOG=json` for JSON lines.
pub(crate) fn init_tracing(default: &str) {
    use tracing_subscriber::EnvFilter;
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new(default));
    let builder = tracing_subscriber::fmt().with_env_filter(filter).with_writer(std::io::stderr);
    let _ = if std::env::var("TDSEARCH_LOG").as_deref() == Ok("json") {
        builder.json().try_init()
    } else {
        builder.try_init()
    };
}

// By value: `main` dispatches every subcommand as `run(Args)`.
#[allow(clippy::needless_pass_by_value)]
pub(crate) fn run(args: Args) -> anyhow::Result<()> {
    let mut config = load_config(args.config.as_deref(), args.data.as_deref())?;
    if let Some(l) = args.listen {
        config.server.listen = l;
    }
    if let Some(w) = args.workers {
        config.workers.count = w;
    }
    if let Some(q) = &args.queue {
        config.queue.url.clone_from(q);
    }
    if let Some(f) = &args.follow {
        config.queue.follow.clone_from(f);
        config.queue.url.clear();
    }
    if let Some(p) = &args.primary_url {
        config.queue.primary_url.clone_from(p);
    }
    config.validate()?;
    // `workers.isolate`: the workers run `tdsearch __compute-job` children of this binary.
    config.workers.exe = std::env::current_exe().ok();
    if args.print_config {
        print!("{}", config.to_toml_string());
        return Ok(());
    }
    if args.healthcheck {
        // Docker reads 1 as unhealthy (2, our usual error code, is reserved there).
        if let Err(e) = healthcheck(&config) {
            eprintln!("tdsearch: {e:#}");
            std::process::exit(1);
        }
        return Ok(());
    }
    init_tracing("info,tower_http=info");
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .thread_name("tdsearch-http")
        .build()
        .context("starting the async runtime")?;
    runtime.block_on(async move {
        let app = Application::build(config).await?;
        let addr = app.local_addr();
        println!("tdsearch listening on http://{addr}");
        let _ = std::io::stdout().flush();
        app.run_until_stopped().await
    })
}

/// `GET /healthz` over a plain TCP connection (no HTTP client in the runtime image).
fn healthcheck(config: &Config) -> anyhow::Result<()> {
    let mut addr = config.server.listen;
    if addr.ip().is_unspecified() {
        addr.set_ip(std::net::Ipv4Addr::LOCALHOST.into());
    }
    let path = format!("{}/healthz", config.server.base_path);
    let mut stream = TcpStream::connect_timeout(&addr, Duration::from_secs(3))
        .with_context(|| format!("connecting to {addr}"))?;
    stream.set_read_timeout(Some(Duration::from_secs(3)))?;
    write!(stream, "GET {path} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n\r\n")?;
    let mut response = String::new();
    let _ = stream.take(4096).read_to_string(&mut response);
    if response.starts_with("HTTP/1.1 200") {
        println!("ok");
        Ok(())
    } else {
        let line = response.lines().next().unwrap_or("no answer");
        anyhow::bail!("unhealthy: {line}")
    }
}
