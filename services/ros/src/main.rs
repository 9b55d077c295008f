//! `s2-ros`: a live job as ordinary ROS 2 topics. It starts the job on a service over zenoh with
//! its user's token (holding the lease), declares a ROS 2 node as rmw_zenoh does, publishes the
//! job's polar state, spike counts, spikes and status, and steers it from ROS 2 topics, until
//! the job ends (Ctrl-C: the lease lapses and the job ends within it).

use anyhow::{Context, Result};
use clap::Parser;
use s2_client::ZenohClient;
use s2_engine::seqgen::{design, SeqGenParams};
use s2_proto::live::Live;
use s2_proto::service::{Submission, Target};
use s2_ros::bridge::{self, Settings, TOPICS};
use std::sync::atomic::AtomicBool;

#[derive(Parser)]
#[command(name = "s2-ros", version, about = "A live s2gate job as ROS 2 topics, over zenoh as rmw_zenoh maps them")]
struct Args {
    /// The job to run live (JSON); without it, the paper's sequence generator of --nodes.
    job: Option<std::path::PathBuf>,
    /// WTA nodes of the sequence generator run without a job file.
    #[arg(long, default_value_t = 16)]
    nodes: u32,
    /// Steps of the sequence generator run without a job file.
    #[arg(long, default_value_t = 100_000)]
    steps: u32,
    /// zenoh endpoint: the lab's router (rmw_zenohd's, or the s2gate lab's), or the service.
    #[arg(long, default_value = "tcp/127.0.0.1:7447")]
    zenoh: String,
    /// zenoh json5 configuration the session starts from (TLS and mTLS certificates).
    #[arg(long)]
    zenoh_config: Option<std::path::PathBuf>,
    /// Key prefix of the service.
    #[arg(long, default_value = "s2/sim")]
    prefix: String,
    #[arg(long, default_value = "sim")]
    target: Target,
    /// Bearer token of the user the bridge acts for.
    #[arg(long, env = "S2_TOKEN", hide_env_values = true)]
    token: String,
    /// The ROS 2 domain.
    #[arg(long, env = "ROS_DOMAIN_ID", default_value_t = 0)]
    domain: u32,
    /// The node's namespace.
    #[arg(long, default_value = "/")]
    namespace: String,
    /// The node's name.
    #[arg(long, default_value = "s2gate")]
    node: String,
    /// The frame of the published points.
    #[arg(long, default_value = "s2gate")]
    frame_id: String,
    /// Tick period in microseconds; 0 runs free.
    #[arg(long, default_value_t = 1000)]
    tick_us: u32,
    /// The lease: how long the job outlives a bridge that stopped.
    #[arg(long, default_value_t = 1000)]
    lease_ms: u32,
    /// The spike-source population that ~/inject and ~/rate drive.
    #[arg(long)]
    input_population: Option<String>,
    /// Seed of ~/rate's Poisson draws.
    #[arg(long, default_value_t = 1)]
    seed: u64,
}

fn main() -> std::process::ExitCode {
    match run(Args::parse()) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(error) => {
            eprintln!("error: {error:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn run(args: Args) -> Result<()> {
    let (job, seqgen) = if let Some(path) = &args.job {
        let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        (s2_proto::codec::job_from_json(&text).with_context(|| format!("{}", path.display()))?, None)
    } else {
        let params = SeqGenParams::sized(args.nodes, args.steps);
        let mut job = design(&params)?.job;
        // A batch, and a polar state, every tick: ROS 2 hears the trajectory step by step.
        job.run.batch_steps = 1;
        (job, Some(params.design))
    };
    let live = Live { tick_us: (args.tick_us > 0).then_some(args.tick_us), lease_ms: args.lease_ms, seqgen };
    let submission = Submission { live: Some(live), ..Submission::new(args.target, job) };
    let settings = Settings {
        domain: args.domain,
        namespace: args.namespace,
        node: args.node,
        frame_id: args.frame_id,
        input_population: args.input_population,
        seed: args.seed,
    };
    let client = ZenohClient::connect_with(
        args.zenoh_config.as_deref(),
        std::slice::from_ref(&args.zenoh),
        &args.prefix,
        &args.token,
    )
    .with_context(|| format!("connecting to {} via {}", args.prefix, args.zenoh))?;
    println!(
        "s2-ros: node {} in namespace {} of ROS domain {}; topics:",
        settings.node, settings.namespace, settings.domain
    );
    for (topic, ty, direction, what) in TOPICS {
        println!("  {topic:<15} {ty:<31} {direction:<13} {what}");
    }
    let stop = AtomicBool::new(false);
    let (status, counts) = bridge::run(&client, &submission, &settings, &stop)?;
    println!(
        "s2-ros: job {} ended {} ({}); {} batches and {} polar states published, {} inputs sent, {} refused",
        status.id,
        status.state.name(),
        status.reason.map_or("steps done", |r| r.as_str()),
        counts.batches,
        counts.polar_states,
        counts.inputs,
        counts.refused
    );
    Ok(())
}
