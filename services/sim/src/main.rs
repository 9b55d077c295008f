//! `s2-sim`: the simulation service — bit-exact CPU runs of the job format over HTTP.

use clap::Parser;
use s2_core::config::Config;
use s2_core::runner::{Runner, SimRunner};
use s2_core::service::{Service, Settings};
use s2_proto::service::Target;
use std::path::PathBuf;
use std::sync::Arc;

#[derive(Parser)]
#[command(
    name = "s2-sim",
    version,
    about = "s2gate simulation service: the board's bit-exact CPU twin as an HTTP job service"
)]
struct Args {
    /// Configuration file (TOML, see deploy/sim.toml); flags override it.
    #[arg(long, env = "S2_SIM_CONFIG")]
    config: Option<PathBuf>,
    /// Jobs run at once (default: the number of cores).
    #[arg(long)]
    workers: Option<usize>,
    #[command(flatten)]
    service: s2_core::ServiceFlags,
}

fn main() -> std::process::ExitCode {
    s2_core::main_with(run())
}

async fn run() -> anyhow::Result<()> {
    let args = Args::parse();
    let config = Config::resolve(args.config.as_deref(), Config { workers: args.workers, ..args.service.overrides() })?;
    let defaults = s2_core::Defaults { http: "127.0.0.1:8081", zenoh: "tcp/127.0.0.1:7448", prefix: "s2/sim" };
    let data = config.data.clone().unwrap_or_else(|| PathBuf::from("data"));
    let auth = s2_core::program::authentication(&config, &data, &defaults)?;
    let store = s2_core::program::open_store(&config, &data, "sim.sqlite")?;
    let workers =
        config.workers.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, std::num::NonZero::get)).max(1);
    let runners: Vec<(Arc<dyn Runner>, Vec<Target>)> =
        (0..workers).map(|_| (Arc::new(SimRunner) as Arc<dyn Runner>, vec![Target::Sim, Target::Any])).collect();
    let settings = Settings {
        quotas: config.quotas.clone(),
        auth,
        max_live: config.max_live(),
        session_limit_cancels_run: config.session_limit_cancels_run.unwrap_or(false),
        retention: config.retention(),
        lab_name: config.name.clone(),
        ..Settings::default()
    };
    let service = Service::with("s2-sim", store, runners, settings);
    s2_core::run_service(service, &config, defaults).await
}
