//! `s2-gateway`: the job services. One core — a durable SQLite job store, worker threads, the
//! HTTP API — serves two binaries: `s2-gateway`, which owns the board (through its transceiver,
//! emulated in-process by default) and also runs CPU jobs, and `s2-sim`, the simulation service.

pub mod config;
pub mod fair;
pub mod http;
pub mod runner;
pub mod service;
pub mod store;
pub mod zenoh_api;

use std::net::SocketAddr;
use std::sync::Arc;

/// Serve `service` over HTTP on `listen` until Ctrl-C or SIGTERM; prints the bound address first
/// (so port 0 can be used) as `NAME listening on http://ADDR`.
pub async fn serve(service: Arc<service::Service>, listen: SocketAddr) -> anyhow::Result<()> {
    let listener =
        tokio::net::TcpListener::bind(listen).await.map_err(|e| anyhow::anyhow!("cannot listen on {listen}: {e}"))?;
    println!("{} listening on http://{}", service.name, listener.local_addr()?);
    serve_on(service, listener, async {
        let ctrl_c = tokio::signal::ctrl_c();
        let mut term =
            tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()).expect("signal handler");
        tokio::select! { _ = ctrl_c => {}, _ = term.recv() => {} }
    })
    .await
}

/// Serve `service` on a bound listener until `shutdown` completes.
pub async fn serve_on(
    service: Arc<service::Service>,
    listener: tokio::net::TcpListener,
    shutdown: impl std::future::Future<Output = ()> + Send + 'static,
) -> anyhow::Result<()> {
    axum::serve(listener, http::router(service.clone())).with_graceful_shutdown(shutdown).await?;
    service.stop();
    Ok(())
}

/// Log to stderr, filtered by `RUST_LOG` (default `info`), coloured only on a terminal.
pub fn init_logging() {
    use std::io::IsTerminal;
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(std::io::stderr().is_terminal())
        .init();
}

/// The `main` of a service binary: logging, a multi-threaded runtime, `run`, and its outcome
/// reported with the error's context chain (exit status 1) rather than a panic or a debug dump.
pub fn main_with(run: impl std::future::Future<Output = anyhow::Result<()>>) -> std::process::ExitCode {
    init_logging();
    let outcome = tokio::runtime::Runtime::new().map_err(anyhow::Error::from).and_then(|rt| rt.block_on(run));
    match outcome {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(error) => {
            eprintln!("error: {error:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

/// Command-line flags of the zenoh API, shared by both services.
#[derive(clap::Args, Debug, Clone)]
pub struct ZenohFlags {
    /// zenoh endpoint to listen on (repeatable) [default: tcp/127.0.0.1 on the service's port].
    #[arg(long)]
    pub zenoh_listen: Vec<String>,
    /// zenoh endpoint to connect to (repeatable), e.g. a router.
    #[arg(long)]
    pub zenoh_connect: Vec<String>,
    /// Prefix of the service's key expressions.
    #[arg(long)]
    pub zenoh_prefix: Option<String>,
    /// Serve no zenoh API.
    #[arg(long)]
    pub no_zenoh: bool,
}

impl ZenohFlags {
    /// The flags as configuration overrides.
    pub fn overrides(&self) -> config::Config {
        config::Config {
            zenoh_listen: if self.no_zenoh {
                Some(Vec::new())
            } else {
                (!self.zenoh_listen.is_empty()).then(|| self.zenoh_listen.clone())
            },
            zenoh_connect: (!self.zenoh_connect.is_empty()).then(|| self.zenoh_connect.clone()),
            zenoh_prefix: self.zenoh_prefix.clone(),
            ..config::Config::default()
        }
    }
}

/// Open the zenoh session of `config` and serve the zenoh API on it in the background; nothing
/// when the configuration listens and connects nowhere.
pub async fn start_zenoh(
    service: Arc<service::Service>,
    config: &config::Config,
    default_listen: &str,
    default_prefix: &str,
) -> anyhow::Result<()> {
    let listen = config.zenoh_listen.clone().unwrap_or_else(|| vec![default_listen.to_string()]);
    let connect = config.zenoh_connect.clone().unwrap_or_default();
    if listen.is_empty() && connect.is_empty() {
        return Ok(());
    }
    let prefix = config.zenoh_prefix.clone().unwrap_or_else(|| default_prefix.to_string());
    let session =
        zenoh::open(zenoh_api::config(&listen, &connect)?).await.map_err(|e| anyhow::anyhow!("opening zenoh: {e}"))?;
    tracing::info!(?listen, ?connect, %prefix, "zenoh session open");
    tokio::spawn(async move {
        if let Err(error) = zenoh_api::serve(service, session, prefix).await {
            tracing::error!(%error, "zenoh API stopped");
        }
    });
    Ok(())
}

/// Where a service listens unless configured otherwise.
pub struct Defaults {
    pub http: &'static str,
    pub zenoh: &'static str,
    pub prefix: &'static str,
}

/// Start `service`'s workers (requeueing what a crash interrupted), its zenoh API and its HTTP API.
pub async fn run_service(
    service: Arc<service::Service>,
    config: &config::Config,
    defaults: Defaults,
) -> anyhow::Result<()> {
    let requeued = service.start()?;
    if !requeued.is_empty() {
        tracing::info!(jobs = ?requeued, "requeued jobs interrupted by the last shutdown");
    }
    start_zenoh(service.clone(), config, defaults.zenoh, defaults.prefix).await?;
    serve(service, config.listen.unwrap_or_else(|| defaults.http.parse().expect("default address"))).await
}
