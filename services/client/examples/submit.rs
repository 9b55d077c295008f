//! Submit a job over HTTP, follow its spike batches as the service stores them, and read its
//! result: `cargo run -p s2-client --example submit -- URL JOB.json [board|sim|any]`, with the
//! token in `$S2_TOKEN` (e.g. `http://127.0.0.1:8080 examples/wta5.json sim`).

use s2_client::{HttpClient, JobService};
use s2_proto::service::{Submission, Target};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [url, path, rest @ ..] = args.as_slice() else {
        return Err("usage: submit URL JOB.json [board|sim|any] (token in $S2_TOKEN)".into());
    };
    let target: Target = rest.first().map_or(Ok(Target::Any), |t| t.parse())?;
    let token = std::env::var("S2_TOKEN").unwrap_or_default();
    let client = HttpClient::new(url).with_token(&token);
    let job = s2_proto::codec::job_from_json(&std::fs::read_to_string(path)?)?;

    let status = client.submit(&Submission::new(target, job))?;
    println!("job {} {}", status.id, status.state.name());
    let mut spikes = 0;
    client.follow(&status.id, 0, &mut |batch| {
        spikes += batch.spikes.len();
        println!("batch {}: steps {}..{}, {} spikes", batch.seq, batch.step_start, batch.step_end, batch.spikes.len());
    })?;
    let result = client.result(&status.id)?;
    let summary = &result.summary;
    println!(
        "completed on {}: {} steps, {} spikes ({spikes} of them recorded and streamed)",
        summary.engine, summary.steps, summary.total_spikes
    );
    Ok(())
}
