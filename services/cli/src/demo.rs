//! `s2 demo`: the whole local stack in one command — the programs `s2-gateway` (with its
//! emulated board) and `s2-sim` started on loopback, the paper's sequence generator submitted to both over HTTP,
//! spikes streamed back, a polar plot written, per-phase times printed, and the verdict on
//! whether board and CPU twin agree bit for bit.

use crate::plot;
use anyhow::{bail, Context, Result};
use clap::Args;
use s2_client::{HttpClient as Client, JobService};
use s2_engine::seqgen::{self, SeqGenParams};
use s2_proto::service::{JobState, JobStatus, Submission, Target};
use s2_proto::{RunResult, VoltageRecord};
use std::io::BufRead;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};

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

/// A service the demo started, stopped when the demo ends, however it ends.
struct Started(Child);

impl Drop for Started {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Where `program` is: beside `s2` (a build's target folder, or an install's bin folder), else
/// on the `PATH`.
fn program(name: &str) -> PathBuf {
    let beside = std::env::current_exe().ok().map(|exe| exe.with_file_name(name));
    beside.filter(|path| path.exists()).unwrap_or_else(|| PathBuf::from(name))
}

/// Start the service `name` on a free loopback port with its jobs in `data`, zenoh off; returns
/// it, its URL and a client holding the local token it made.
fn start(name: &str, data: &Path) -> Result<(Started, String, Client)> {
    let path = program(name);
    let child = Command::new(&path)
        .args(["--listen", "127.0.0.1:0", "--no-zenoh", "--data"])
        .arg(data)
        .env("RUST_LOG", std::env::var("RUST_LOG").unwrap_or_else(|_| "warn".into()))
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .spawn()
        .with_context(|| {
            format!(
                "starting {}: s2 demo runs the services {name} beside it (cargo build --release builds them)",
                path.display()
            )
        })?;
    let mut started = Started(child);
    let mut stdout = std::io::BufReader::new(started.0.stdout.take().expect("piped"));
    let mut line = String::new();
    stdout.read_line(&mut line).with_context(|| format!("reading {name}'s first line"))?;
    let Some(url) = line.trim().split_once("listening on ").map(|(_, url)| url.to_string()) else {
        bail!("{name} did not start (its first line: {:?}; its errors are above)", line.trim());
    };
    // The rest of its output is not the demo's: read and dropped, so the service never waits on it.
    std::thread::spawn(move || std::io::copy(&mut stdout, &mut std::io::sink()));
    let token = std::fs::read_to_string(data.join("local-token"))
        .with_context(|| format!("reading the local token {name} made in {}", data.display()))?;
    Ok((started, url.clone(), Client::new(&url).with_token(token.trim())))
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
    // The gateway runs its emulated board in-process (no --board): the PE program on every PE.
    let (gateway_service, gateway_url, gateway) = start("s2-gateway", &data.join("gateway"))?;
    let (sim_service, sim_url, sim) = start("s2-sim", &data.join("sim"))?;
    eprintln!("gateway (emulated board) on {gateway_url}; simulation service on {sim_url}");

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

    let voltage_bits = |r: &RunResult| r.voltages.iter().map(s2_proto::VoltageTrace::bits).collect::<Vec<_>>();
    let spikes = on_board.spikes().count();
    let samples: usize = on_board.voltages.iter().map(|t| t.values.len()).sum();
    drop((gateway_service, sim_service));
    let _ = std::fs::remove_dir_all(&data);
    if on_board.batches == on_sim.batches && voltage_bits(&on_board) == voltage_bits(&on_sim) {
        say!("board and sim agree bit for bit: {spikes} spikes and {samples} voltage samples identical");
        Ok(())
    } else {
        bail!("board and sim DISAGREE: this is a bug, please report it with the job")
    }
}
