//! `s2-sim`: the simulation service — bit-exact CPU runs of the job format over HTTP.

use anyhow::Context;
use clap::Parser;
use s2_gateway::runner::{Runner, SimRunner};
use s2_gateway::service::Service;
use s2_gateway::store::Store;
use s2_proto::service::Target;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;

#[derive(Parser)]
#[command(
    name = "s2-sim",
    version,
    about = "s2gate simulation service: the board's bit-exact CPU twin as an HTTP job service"
)]
struct Args {
    /// HTTP address (loopback by default; port 0 picks a free port).
    #[arg(long, default_value = "127.0.0.1:8081")]
    listen: SocketAddr,
    /// Directory of the job store.
    #[arg(long, default_value = "data")]
    data: PathBuf,
    /// Jobs run at once (default: the number of cores).
    #[arg(long)]
    workers: Option<usize>,
}

#[tokio::main(flavor = "multi_thread")]
async fn main() -> anyhow::Result<()> {
    s2_gateway::init_logging();
    let args = Args::parse();
    let store = Store::open(&args.data.join("sim.sqlite")).context("opening the job store")?;
    let workers = args.workers.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get())).max(1);
    let runners: Vec<(Arc<dyn Runner>, Vec<Target>)> =
        (0..workers).map(|_| (Arc::new(SimRunner) as Arc<dyn Runner>, vec![Target::Sim, Target::Any])).collect();
    let service = Service::new("s2-sim", store, runners);
    let requeued = service.start()?;
    if !requeued.is_empty() {
        tracing::info!(jobs = ?requeued, "requeued jobs interrupted by the last shutdown");
    }
    s2_gateway::serve(service, args.listen).await
}
