//! [`Application`]: build (open the store, recover, load the index, bind), run, shut down.

use std::net::SocketAddr;
use std::time::Duration;

use tokio_util::sync::CancellationToken;

use crate::config::Config;
use crate::routes::router;
use crate::state::AppState;
use tdsearch_engine::Engine;
use tdsearch_engine::WorkerPool;

/// How long shutdown waits for running jobs before leaving them to `recover` at the next start.
const WORKER_GRACE: Duration = Duration::from_secs(30);

/// The running service: a bound listener, the engine and its worker pool.
#[derive(Debug)]
pub struct Application {
    listener: tokio::net::TcpListener,
    addr: SocketAddr,
    state: AppState,
    pool: WorkerPool,
    shutdown: CancellationToken,
}

/// Stops an [`Application`] from outside (tests, embedding).
#[derive(Debug, Clone)]
pub struct ShutdownHandle(CancellationToken);

impl ShutdownHandle {
    /// Begins a graceful shutdown.
    pub fn shutdown(&self) {
        self.0.cancel();
    }
}

impl Application {
    /// Opens the store in `config.store.data_dir` (migrations run there), requeues jobs that
    /// were running when the last process stopped, loads the index, starts the workers and
    /// binds `config.server.listen`.
    pub async fn build(config: Config) -> anyhow::Result<Self> {
        let opts = config.engine_options()?;
        let engine = tokio::task::spawn_blocking(move || Engine::open(&opts)).await??;
        let n_workers =
            if config.workers.enabled && !config.is_replica() { config.worker_count() } else { 0 };
        let pool = WorkerPool::start(engine.clone(), n_workers)?;
        let listener = tokio::net::TcpListener::bind(config.server.listen)
            .await
            .map_err(|e| anyhow::anyhow!("cannot listen on {}: {e}", config.server.listen))?;
        let addr = listener.local_addr()?;
        let shutdown = CancellationToken::new();
        let state = AppState::new(config, engine, shutdown.clone())?;
        let warm = state.engine().warm_started();
        metrics::gauge!("tdsearch_warm_start").set(if warm { 1.0 } else { 0.0 });
        Ok(Self { listener, addr, state, pool, shutdown })
    }

    /// The bound port (useful with port 0).
    pub fn port(&self) -> u16 {
        self.addr.port()
    }

    /// The bound address.
    pub fn local_addr(&self) -> SocketAddr {
        self.addr
    }

    /// The engine (store, queue, index).
    pub fn engine(&self) -> &Engine {
        self.state.engine()
    }

    /// A handle that stops the service gracefully.
    pub fn shutdown_handle(&self) -> ShutdownHandle {
        ShutdownHandle(self.shutdown.clone())
    }

    /// Serves until SIGTERM, ctrl-c or the [`ShutdownHandle`]; then stops accepting, lets
    /// in-flight requests finish, lets workers finish their current job (or leaves it to be
    /// requeued at the next start) and flushes the store.
    pub async fn run_until_stopped(self) -> anyhow::Result<()> {
        let Self { listener, addr, state, pool, shutdown } = self;
        tracing::info!(%addr, "listening");
        let engine = state.engine().clone();
        // A connection must deliver its request head within the upload deadline, else it is
        // closed: without this, clients that never finish their headers (slow-loris) hold a
        // socket forever (RELIABILITY.md F1). The body has its own deadline (tower-http).
        let state_header_timeout = state.config().upload_deadline();
        let app = router(state);
        let token = shutdown.clone();
        tokio::spawn(async move {
            wait_for_signal().await;
            tracing::info!("shutdown signal received");
            token.cancel();
        });
        let header_timeout = state_header_timeout;
        let served = serve(listener, app, shutdown.clone(), header_timeout).await;
        shutdown.cancel();
        tracing::info!("HTTP server stopped; stopping workers");
        let finished = tokio::task::spawn_blocking(move || pool.stop(WORKER_GRACE)).await?;
        if !finished {
            tracing::warn!("a job was still running; it will run again at the next start");
        }
        // The workers have stopped: a graph written now loads next time with (almost) nothing
        // to reconcile.
        let saving = engine.clone();
        let saved = tokio::task::spawn_blocking(move || saving.save_graphs()).await?;
        if saved > 0 {
            tracing::info!(graphs = saved, "approximate indexes saved");
        }
        engine.store().flush_async().await.map_err(|e| anyhow::anyhow!("final flush: {e}"))?;
        // Last: the in-memory names, labels and vectors, for the next start to read instead of
        // every record. Not when a job outlived the grace period: its worker may still write.
        if finished {
            let warming = engine.clone();
            let start = std::time::Instant::now();
            match tokio::task::spawn_blocking(move || warming.save_warm_start()).await? {
                Ok(0) => {}
                Ok(bytes) => tracing::info!(
                    mb = bytes as f64 / 1e6,
                    secs = start.elapsed().as_secs_f64(),
                    "warm-start file written"
                ),
                Err(e) => {
                    tracing::warn!(error = %e, "no warm-start file: the next start reads the store")
                }
            }
        }
        tracing::info!("store flushed; bye");
        served.map_err(Into::into)
    }
}

/// Resolves at the first SIGINT (Ctrl-C) or SIGTERM: what stops `serve` and `worker`.
pub async fn wait_for_signal() {
    let ctrl_c = async {
        if tokio::signal::ctrl_c().await.is_err() {
            std::future::pending::<()>().await;
        }
    };
    #[cfg(unix)]
    let term = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(_) => std::future::pending::<()>().await,
        }
    };
    #[cfg(not(unix))]
    let term = std::future::pending::<()>();
    tokio::select! {
        () = ctrl_c => {}
        () = term => {}
    }
}

/// Accepts connections until `shutdown`, serving each with hyper's HTTP/1 + HTTP/2 builder
/// (what `axum::serve` does) plus a header-read timeout, which `axum::serve` cannot set. On
/// shutdown it stops accepting and waits for in-flight connections to finish.
async fn serve(
    listener: tokio::net::TcpListener,
    app: axum::Router,
    shutdown: CancellationToken,
    header_timeout: Duration,
) -> std::io::Result<()> {
    use hyper_util::rt::{TokioExecutor, TokioIo, TokioTimer};
    use hyper_util::server::conn::auto;
    use hyper_util::service::TowerToHyperService;

    let graceful = hyper_util::server::graceful::GracefulShutdown::new();
    let mut builder = auto::Builder::new(TokioExecutor::new());
    builder.http1().timer(TokioTimer::new()).header_read_timeout(header_timeout);
    loop {
        let (stream, peer) = tokio::select! {
            accepted = listener.accept() => match accepted {
                Ok(accepted) => accepted,
                Err(e) => {
                    // Out of file descriptors and the like: back off instead of spinning.
                    tracing::warn!(error = %e, "accept failed");
                    tokio::time::sleep(Duration::from_millis(50)).await;
                    continue;
                }
            },
            () = shutdown.cancelled() => break,
        };
        let _ = stream.set_nodelay(true);
        // The peer address, for rate limits of requests without an API key.
        let app = app.clone();
        let service = TowerToHyperService::new(tower::service_fn(
            move |mut req: axum::http::Request<hyper::body::Incoming>| {
                req.extensions_mut().insert(axum::extract::ConnectInfo(peer));
                tower::ServiceExt::oneshot(app.clone(), req)
            },
        ));
        let conn = builder.serve_connection(TokioIo::new(stream), service).into_owned();
        let conn = graceful.watch(conn);
        tokio::spawn(async move {
            if let Err(e) = conn.await {
                tracing::debug!(error = %e, "connection closed with an error");
            }
        });
    }
    drop(listener);
    graceful.shutdown().await;
    Ok(())
}
