//! `s2-gateway`: owns the board and serves jobs for it (and CPU jobs) over HTTP.

use anyhow::Context;
use clap::Parser;
use s2_board::mapper::{MapOptions, StimulusMode};
use s2_board::server::{spawn, Faults};
use s2_gateway::runner::{BoardRunner, Runner, SimRunner};
use s2_gateway::service::Service;
use s2_gateway::store::Store;
use s2_proto::service::Target;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

#[derive(Parser)]
#[command(name = "s2-gateway", version, about = "s2gate gateway: the lab's board as an HTTP job service")]
struct Args {
    /// HTTP address (loopback by default; port 0 picks a free port).
    #[arg(long, default_value = "127.0.0.1:8080")]
    listen: SocketAddr,
    /// Directory of the job store.
    #[arg(long, default_value = "data")]
    data: PathBuf,
    /// The board's transceiver address. Without it an emulated board runs in-process.
    #[arg(long)]
    board: Option<SocketAddr>,
    /// Store all source spikes on the chip instead of generating them there.
    #[arg(long)]
    stored_stimulus: bool,
    /// Pace board ticks to this many microseconds (default: free-running).
    #[arg(long)]
    tick_us: Option<u64>,
}

#[tokio::main(flavor = "multi_thread")]
async fn main() -> anyhow::Result<()> {
    s2_gateway::init_logging();
    let args = Args::parse();
    let (addr, _emulator) = match args.board {
        Some(addr) => (addr, None),
        None => {
            let emulator =
                spawn("127.0.0.1:0".parse().unwrap(), Faults::default()).context("starting the emulated board")?;
            tracing::info!(addr = %emulator.addr(), "emulated board started in-process");
            (emulator.addr(), Some(emulator))
        }
    };
    let store = Store::open(&args.data.join("gateway.sqlite")).context("opening the job store")?;
    let board: Arc<dyn Runner> = Arc::new(BoardRunner {
        addr,
        options: MapOptions {
            stimulus: if args.stored_stimulus { StimulusMode::Stored } else { StimulusMode::Procedural },
            ..MapOptions::default()
        },
        tick_period: args.tick_us.map(Duration::from_micros),
    });
    let sim: Arc<dyn Runner> = Arc::new(SimRunner);
    let service =
        Service::new("s2-gateway", store, vec![(board, vec![Target::Board, Target::Any]), (sim, vec![Target::Sim])]);
    let requeued = service.start()?;
    if !requeued.is_empty() {
        tracing::info!(jobs = ?requeued, "requeued jobs interrupted by the last shutdown");
    }
    s2_gateway::serve(service, args.listen).await
}
