//! `s2 demo`: the whole local stack in one command — a gateway with its emulated board and a
//! simulation service on loopback, the paper's sequence generator submitted to both over HTTP,
//! spikes streamed back, a polar plot written, per-phase times printed, and the verdict on
//! whether board and CPU twin agree bit for bit.

use crate::plot;
use anyhow::{bail, Context, Result};
use clap::Args;
use s2_board::mapper::MapOptions;
use s2_board::server::{spawn, Faults};
use s2_client::{HttpClient as Client, JobService};
use s2_core::runner::{BoardRunner, Runner, SimRunner};
use s2_core::service::Service;
use s2_core::store::Store;
use s2_engine::seqgen::{self, SeqGenParams};
use s2_proto::service::{JobState, JobStatus, Submission, Target};
use s2_proto::{RunResult, VoltageRecord};
use std::path::PathBuf;
use std::sync::Arc;

#[derive(Args)]
pub(crate) struct DemoArgs {
    /// WTA nodes of the sequence generator.
    #[arg(long, default_value_t = 64)]
    nodes: u32,
    #[arg(long, default_value_t = 3000)]
    steps: u32,
    /// Where the plots go.
    #[arg(long, default_value = "demo")]
    out_dir: PathBuf,
}

/// Start a service on a free loopback port inside `runtime`; returns its URL and a client that
/// holds the service's token.
fn start(runtime: &tokio::runtime::Runtime, service: Arc<Service>) -> Result<(String, Client)> {
    service.start()?;
    let listener = runtime.block_on(tokio::net::TcpListener::bind("127.0.0.1:0"))?;
    let url = format!("http://{}", listener.local_addr()?);
    let client = Client::new(&url).with_token(service.auth.local_token().expect("an in-process service's token"));
    runtime.spawn(s2_core::program::serve_on(service, listener, Default::default(), std::future::pending()));
    Ok((url, client))
}

fn phase_times(status: &JobStatus) -> String {
    let at = |state: JobState| status.history.iter().rev().find(|t| t.state == state).map(|t| t.at_ms);
    let span = |from: JobState, to: JobState| match (at(from), at(to)) {
        (Some(a), Some(b)) => format!("{} ms", b.saturating_sub(a)),
        _ => "-".into(),
    };
    format!(
        "queued→mapping {}, map {}, load {}, run {}, read {}",
        span(JobState::Queued, JobState::Mapping),
        span(JobState::Mapping, JobState::Loading),
        span(JobState::Loading, JobState::Running),
        span(JobState::Running, JobState::Reading),
        span(JobState::Reading, JobState::Completed)
    )
}

fn follow(client: &Client, submission: &Submission, label: &str) -> Result<(JobStatus, RunResult)> {
    let status = client.submit(submission)?;
    let mut spikes = 0;
    client.follow(&status.id, 0, &mut |batch| spikes += batch.spikes.len())?;
    let end = client.status(&status.id)?;
    if end.state != JobState::Completed {
        bail!("{label} job {} ended {}: {}", end.id, end.state.name(), end.message.unwrap_or_default());
    }
    eprintln!("{label}: job {} completed, {spikes} spikes streamed", end.id);
    Ok((end, client.result(&status.id)?))
}

pub(crate) fn run(args: &DemoArgs) -> Result<()> {
    let data = std::env::temp_dir().join(format!("s2-demo-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&data);
    let runtime = tokio::runtime::Runtime::new()?;
    let emulator = spawn("127.0.0.1:0".parse().unwrap(), Faults::default()).context("starting the emulated board")?;
    let board: Arc<dyn Runner> = Arc::new(BoardRunner::new(emulator.addr(), MapOptions::default(), None));
    let gateway = Service::new(
        "s2-gateway",
        Store::open(&data.join("gateway.sqlite"))?,
        vec![(board, vec![Target::Board, Target::Any])],
    );
    let sim = Service::new(
        "s2-sim",
        Store::open(&data.join("sim.sqlite"))?,
        vec![(Arc::new(SimRunner) as Arc<dyn Runner>, vec![Target::Sim, Target::Any])],
    );
    let ((gateway_url, gateway), (sim_url, sim)) = (start(&runtime, gateway)?, start(&runtime, sim)?);
    eprintln!("gateway (emulated board at udp/{}) on {gateway_url}; simulation service on {sim_url}", emulator.addr());

    let mut design = seqgen::design(&SeqGenParams::sized(args.nodes, args.steps))?;
    design.job.network.populations[0].record.voltages = VoltageRecord::All;
    let job = design.job;
    let (board_status, on_board) =
        follow(&gateway, &Submission { owner: "demo".into(), ..Submission::new(Target::Board, job.clone()) }, "board")?;
    let (_, on_sim) = follow(&sim, &Submission { owner: "demo".into(), ..Submission::new(Target::Sim, job) }, "sim")?;
    say!("board phases: {}", phase_times(&board_status));

    std::fs::create_dir_all(&args.out_dir).with_context(|| format!("creating {}", args.out_dir.display()))?;
    let trajectory = seqgen::decode(&on_board, args.nodes, None)?;
    // Complete dwells only: the first and last are cut by the run, their radius too young.
    let shown: Vec<_> =
        trajectory.points.iter().zip(&trajectory.dwells).filter(|(_, d)| d.complete).map(|(p, _)| p).collect();
    let points: Vec<(f64, f64)> = shown.iter().map(|p| (p.phi, p.r)).collect();
    let steps: Vec<u32> = shown.iter().map(|p| p.step_start).collect();
    let title = format!("sequence generator N={} on the emulated board", args.nodes);
    let (polar, raster) = (args.out_dir.join("polar.svg"), args.out_dir.join("raster.svg"));
    plot::write(&polar, &plot::polar(&title, None, &points, Some(&steps)))?;
    plot::write(&raster, &plot::raster(&on_board))?;
    say!(
        "trajectory: {} dwells, rotation {:?}; plots: {} and {}",
        trajectory.dwells.len(),
        trajectory.rotation,
        polar.display(),
        raster.display()
    );

    let voltage_bits = |r: &RunResult| r.voltages.iter().map(|t| t.bits()).collect::<Vec<_>>();
    let spikes = on_board.spikes().count();
    let samples: usize = on_board.voltages.iter().map(|t| t.values.len()).sum();
    let _ = std::fs::remove_dir_all(&data);
    if on_board.batches == on_sim.batches && voltage_bits(&on_board) == voltage_bits(&on_sim) {
        say!("board and sim agree bit for bit: {spikes} spikes and {samples} voltage samples identical");
        Ok(())
    } else {
        bail!("board and sim DISAGREE: this is a bug, please report it with the job")
    }
}
