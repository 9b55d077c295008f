//! A live job over zenoh, as a robot holds one: submit the job with its lease, inject spikes into
//! a spike-source population while it runs, and read the spike batches it publishes:
//! `cargo run -p s2-client --features zenoh --example live -- ENDPOINT PREFIX JOB.json SOURCE`,
//! with the token in `$S2_TOKEN` (e.g. `tcp/127.0.0.1:7447 s2/sim examples/wta5.json kick`).

use s2_client::ZenohClient;
use s2_proto::live::{Inject, Live, LiveInput};
use s2_proto::service::{Submission, Target};
use std::time::Duration;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [endpoint, prefix, path, source] = args.as_slice() else {
        return Err("usage: live ENDPOINT PREFIX JOB.json SOURCE (token in $S2_TOKEN)".into());
    };
    let token = std::env::var("S2_TOKEN").unwrap_or_default();
    let client = ZenohClient::connect(std::slice::from_ref(endpoint), prefix, &token)?;
    let job = s2_proto::codec::job_from_json(&std::fs::read_to_string(path)?)?;
    let steps = job.run.steps;
    // Paced at 1 ms a step, as the chip runs; the lease is kept while `live` lives.
    let submission =
        Submission { live: Some(Live { tick_us: Some(1000), ..Live::default() }), ..Submission::new(Target::Any, job) };
    let mut live = client.start_live(&submission)?;
    let (mut spikes, mut last_step) = (0, 0);
    let mut injected = 0;
    while last_step + 1 < steps {
        // Neuron 0 of the source fires every 20 steps from now on (at the next step the job takes).
        if injected <= last_step / 20 {
            live.send(None, LiveInput::Inject(Inject { population: source.clone(), neurons: vec![0] }))?;
            injected += 1;
        }
        match live.next_batch(Duration::from_secs(10))? {
            Some(batch) => {
                spikes += batch.spikes.len();
                last_step = batch.step_end.saturating_sub(1);
            }
            None => return Err("no spike batch for 10 s".into()),
        }
    }
    live.release();
    println!("{steps} steps live: {spikes} spikes, {injected} inputs injected");
    Ok(())
}
