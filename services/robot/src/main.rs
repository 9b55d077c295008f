//! `s2-arm`: a robot in a program. It starts a live sequence-generator job on a service over
//! zenoh, holds its lease, follows the decoded trajectory (x, y) = r·(cos phi, sin phi) with a
//! simulated 2-joint planar arm, changes direction, speed and radius on a timetable, and prints
//! what it did (and, with `--csv`, every control step).

mod arm;

use anyhow::{bail, Context, Result};
use arm::Arm;
use clap::Parser;
use s2_client::{JobService, ZenohClient};
use s2_engine::seqgen::{design, SeqGenParams};
use s2_proto::live::{Live, LiveInput, Radius, SeqGenControl, SeqGenDirection, Speed};
use s2_proto::service::{JobState, Submission, Target};
use std::io::Write;
use std::time::{Duration, Instant};

#[derive(Parser)]
#[command(name = "s2-arm", version, about = "Example robot: a 2-joint arm steering a live sequence generator")]
struct Args {
    /// zenoh endpoint of the service or the lab's router.
    #[arg(long, default_value = "tcp/127.0.0.1:7448")]
    zenoh: String,
    /// zenoh json5 configuration the session starts from (TLS and mTLS certificates).
    #[arg(long)]
    zenoh_config: Option<std::path::PathBuf>,
    /// Key prefix of the service.
    #[arg(long, default_value = "s2/sim")]
    prefix: String,
    #[arg(long, value_parser = ["sim", "board", "any"], default_value = "sim")]
    target: String,
    /// Bearer token.
    #[arg(long, env = "S2_TOKEN", hide_env_values = true)]
    token: String,
    /// WTA nodes of the sequence generator.
    #[arg(long, default_value_t = 16)]
    nodes: u32,
    /// Length of the run in ticks (steps).
    #[arg(long, default_value_t = 6000)]
    ticks: u32,
    /// Tick period in microseconds; 0 runs free.
    #[arg(long, default_value_t = 1000)]
    tick_us: u32,
    /// Write every control step as CSV here.
    #[arg(long)]
    csv: Option<std::path::PathBuf>,
}

/// The timetable: at which share of the run which command goes out.
fn timetable() -> Vec<(f64, &'static str, SeqGenControl)> {
    vec![
        (0.3, "reverse", SeqGenControl { direction: Some(SeqGenDirection::Descending), ..SeqGenControl::default() }),
        (0.55, "faster", SeqGenControl { speed: Some(Speed::DwellSteps(30.0)), ..SeqGenControl::default() }),
        (
            0.75,
            "smaller radius",
            SeqGenControl { radius: Some(Radius::Relative(0.4.into())), ..SeqGenControl::default() },
        ),
    ]
}

fn main() -> std::process::ExitCode {
    s2_client::serialize_tls_links();
    match run(Args::parse()) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(error) => {
            eprintln!("error: {error:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn run(args: Args) -> Result<()> {
    let mut params = SeqGenParams::sized(args.nodes, args.ticks);
    params.control.speed_isi = 20.0.into();
    let mut job = design(&params)?.job;
    // A batch (and a polar state) every tick: the arm follows the network step by step.
    job.run.batch_steps = 1;
    let target = match args.target.as_str() {
        "board" => Target::Board,
        "any" => Target::Any,
        _ => Target::Sim,
    };
    let live = Live {
        tick_us: (args.tick_us > 0).then_some(args.tick_us),
        lease_ms: 1000,
        seqgen: Some(params.design.clone()),
    };
    let client = ZenohClient::connect_with(
        args.zenoh_config.as_deref(),
        std::slice::from_ref(&args.zenoh),
        &args.prefix,
        &args.token,
    )
    .with_context(|| format!("connecting to {} via {}", args.prefix, args.zenoh))?;
    let submission = Submission { live: Some(live), ..Submission::new(target, job) };
    let mut job = client.start_live(&submission)?;
    println!("live job {} started: N = {}, {} ticks", job.id, args.nodes, args.ticks);

    let mut csv = match &args.csv {
        Some(path) => {
            let mut file = std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?;
            writeln!(file, "step,node,phi,r,target_x,target_y,q1,q2,x,y")?;
            Some(file)
        }
        None => None,
    };
    let mut arm = Arm::default();
    let mut commands = timetable().into_iter().peekable();
    let (mut states, mut error_sum, mut last_node, mut moves) = (0u64, 0.0, None, Vec::new());
    let mut last_print = Instant::now();
    let started = Instant::now();
    loop {
        let Some(state) = job.next_polar(Duration::from_millis(200))? else {
            let status = job.status()?;
            if status.state.is_terminal() {
                break;
            }
            if started.elapsed() > Duration::from_secs(30) && states == 0 {
                bail!("no trajectory from job {} after 30 s (state {})", job.id, status.state.name());
            }
            continue;
        };
        states += 1;
        while let Some((share, what, control)) =
            commands.next_if(|(share, ..)| state.step as f64 >= share * args.ticks as f64)
        {
            job.send(None, LiveInput::SeqGen(control))?;
            println!("step {:>6}: {what} (at {:.0} % of the run)", state.step, share * 100.0);
        }
        if last_node != Some(state.node) {
            if let Some(previous) = last_node {
                let n = args.nodes as i64;
                let step = (state.node as i64 - previous as i64).rem_euclid(n);
                moves.push(if step == n - 1 { -1 } else { step });
            }
            last_node = Some(state.node);
        }
        let goal = arm::target(state.phi, state.r);
        let hand = arm.follow(goal);
        error_sum += ((hand.0 - goal.0).powi(2) + (hand.1 - goal.1).powi(2)).sqrt();
        if let Some(file) = csv.as_mut() {
            writeln!(
                file,
                "{},{},{:.5},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4}",
                state.step, state.node, state.phi, state.r, goal.0, goal.1, arm.q.0, arm.q.1, hand.0, hand.1
            )?;
        }
        if last_print.elapsed() > Duration::from_millis(500) {
            last_print = Instant::now();
            println!(
                "step {:>6}: node {:>3}  phi {:5.2}  r {:4.2}  joints ({:6.2}, {:6.2})  hand ({:5.2}, {:5.2})",
                state.step, state.node, state.phi, state.r, arm.q.0, arm.q.1, hand.0, hand.1
            );
        }
        if state.step >= args.ticks {
            break;
        }
    }
    // The job ends with its last tick; wait for its final status.
    let deadline = Instant::now() + Duration::from_secs(10);
    let status = loop {
        let status = client.status(&job.id)?;
        if status.state.is_terminal() || Instant::now() > deadline {
            break status;
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let counters = status.live.clone().unwrap_or_default();
    let forward = moves.iter().filter(|&&m| m == 1).count();
    let backward = moves.iter().filter(|&&m| m == -1).count();
    println!(
        "done: {} ({}), {states} polar states, handovers {forward} ascending / {backward} descending, mean tracking error {:.3}",
        status.state.name(),
        status.reason.map_or("steps done", |r| r.as_str()),
        error_sum / states.max(1) as f64
    );
    println!(
        "counters: {} inputs applied, {} dropped, {} gaps, {} late ticks, {} outputs dropped",
        counters.inputs_applied,
        counters.inputs_dropped,
        counters.input_gaps,
        counters.late_ticks,
        counters.outputs_dropped
    );
    if status.state != JobState::Completed {
        bail!("job {} ended {}: {}", status.id, status.state.name(), status.message.unwrap_or_default());
    }
    Ok(())
}
