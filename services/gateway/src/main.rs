//! `s2-gateway`: owns the board and serves jobs for it (and CPU jobs) over HTTP.

use anyhow::Context;
use clap::Parser;
use s2_board::board::BoardKind;
use s2_board::cache::ImageCache;
use s2_board::mapper::{MapOptions, StimulusMode};
use s2_board::server::{spawn_board, Faults};
use s2_core::config::Config;
use s2_core::runner::{BoardRunner, Runner, SimRunner};
use s2_core::service::{Service, Settings};
use s2_proto::service::Target;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

#[derive(Parser)]
#[command(name = "s2-gateway", version, about = "s2gate gateway: the lab's board as an HTTP job service")]
struct Args {
    /// Configuration file (TOML, see deploy/gateway.toml); flags override it.
    #[arg(long, env = "S2_GATEWAY_CONFIG")]
    config: Option<PathBuf>,
    /// The board's transceiver address. Without it an emulated board runs in-process.
    #[arg(long)]
    board: Option<SocketAddr>,
    /// The board's chips (default: 1); the emulated board is of this kind, and a board at
    /// --board must be.
    #[arg(long, value_enum)]
    board_chips: Option<BoardKind>,
    /// Store all source spikes on the chip instead of generating them there.
    #[arg(long)]
    stored_stimulus: bool,
    /// Pace board ticks to this many microseconds (default: free-running).
    #[arg(long)]
    tick_us: Option<u64>,
    /// Board faults in a row that quarantine the board [default: 3].
    #[arg(long)]
    quarantine_after: Option<u32>,
    #[command(flatten)]
    service: s2_core::ServiceFlags,
}

fn main() -> std::process::ExitCode {
    s2_core::main_with(run())
}

async fn run() -> anyhow::Result<()> {
    let args = Args::parse();
    let config = Config::resolve(
        args.config.as_deref(),
        Config {
            board: args.board,
            board_chips: args.board_chips,
            stored_stimulus: args.stored_stimulus.then_some(true),
            tick_us: args.tick_us,
            quarantine_after: args.quarantine_after,
            ..args.service.overrides()
        },
    )?;
    let chips = config.board_chips.unwrap_or_default();
    let (addr, _emulator) = if let Some(addr) = config.board {
        (addr, None)
    } else {
        let emulator = spawn_board("127.0.0.1:0".parse().unwrap(), Faults::default(), chips)
            .context("starting the emulated board")?;
        tracing::info!(addr = %emulator.addr(), %chips, "emulated board started in-process");
        (emulator.addr(), Some(emulator))
    };
    let defaults = s2_core::Defaults { http: "127.0.0.1:8080", zenoh: "tcp/127.0.0.1:7447", prefix: "s2/gateway" };
    let data = config.data.clone().unwrap_or_else(|| PathBuf::from("data"));
    let auth = s2_core::program::authentication(&config, &data, &defaults)?;
    let store = s2_core::program::open_store(&config, &data, "gateway.sqlite")?;
    let options = MapOptions {
        stimulus: if config.stored_stimulus == Some(true) { StimulusMode::Stored } else { StimulusMode::Procedural },
        board: chips,
        ..MapOptions::default()
    };
    let cache_bytes =
        config.board_cache_mib.map_or(ImageCache::DEFAULT_BYTES, |mib| (mib as usize).saturating_mul(1 << 20));
    let mut board = BoardRunner::with_cache(addr, options, config.tick_us.map(Duration::from_micros), cache_bytes);
    board.packing = config.board_packing.unwrap_or(true);
    let board: Arc<dyn Runner> = Arc::new(board);
    let sim: Arc<dyn Runner> = Arc::new(SimRunner);
    let window = std::time::Duration::from_secs(config.fair_share_window_s.unwrap_or(3600));
    let settings = Settings {
        scheduler: Box::new(s2_core::scheduler::FairShare { window }),
        quotas: config.quotas.clone(),
        auth,
        quarantine_after: config.quarantine_after.unwrap_or(3),
        max_live: config.max_live(),
        session_limit_cancels_run: config.session_limit_cancels_run.unwrap_or(false),
        retention: config.retention(),
        lab_name: config.name.clone(),
    };
    let runners = vec![(board, vec![Target::Board, Target::Any]), (sim, vec![Target::Sim])];
    let service = Service::with("s2-gateway", store, runners, settings);
    s2_core::run_service(service, &config, defaults).await
}
