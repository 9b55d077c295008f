//! `s2 seqgen`: design, decode, tune and fit the paper's sequence generator.

use crate::plot;
use crate::run::read_result;
use anyhow::{Context, Result};
use clap::{Args, Subcommand};
use s2_engine::seqgen::{self, Direction, SeqGenParams, SeqGenRequest, Shape};
use s2_proto::{codec, PerNeuron};
use std::path::{Path, PathBuf};

#[derive(Subcommand)]
pub(crate) enum SeqGenCommand {
    /// Build a sequence-generator job by the paper's tuning rules and print it (JSON).
    Design(DesignArgs),
    /// Decode a run's spikes into a polar trajectory.
    Decode(DecodeArgs),
    /// Tuning curves: modulatory ISI → dwell time and → readout rate, by one batch run each.
    Tune(TuneArgs),
    /// Fit per-node readout ISIs to a target shape in one batched grid search.
    Fit(FitArgs),
}

/// The free parameters and the control, shared by every subcommand.
#[derive(Args, Clone)]
pub(crate) struct DesignArgs {
    /// Number of WTA nodes.
    #[arg(long, short = 'n', default_value_t = 16)]
    nodes: u32,
    /// Inter-spike interval of the active node, in steps.
    #[arg(long, default_value_t = 10)]
    t_isi: u32,
    /// WTA threshold.
    #[arg(long, default_value_t = 1.0)]
    theta: f32,
    /// The tuning rules' small constant.
    #[arg(long, default_value_t = 0.01)]
    eps: f32,
    /// Steps to run.
    #[arg(long, default_value_t = 2000)]
    steps: u32,
    /// WTA node kicked at step 0.
    #[arg(long, default_value_t = 0)]
    kick: u32,
    /// Further kicks, e.g. `--kick-at 500:3` kicks node 3 at step 500 (repeatable).
    #[arg(long = "kick-at", value_parser = parse_kick)]
    kicks: Vec<(u32, u32)>,
    /// Direction from step 0: ascending, descending or hold.
    #[arg(long, default_value = "ascending", value_parser = parse_direction)]
    direction: Direction,
    /// Direction changes, e.g. `--switch 1000:descending` (repeatable).
    #[arg(long = "switch", value_parser = parse_switch)]
    switches: Vec<(u32, Direction)>,
    /// Rotation modulatory ISI in steps, to a quarter step (e.g. 6.5): one value, or one per
    /// node separated by commas (speed).
    #[arg(long, default_value = "20", value_parser = parse_speeds)]
    speed_isi: PerNeuron<f64>,
    /// Wanted dwell per node in steps instead of `--speed-isi`: one value, or one per node
    /// separated by commas. Met through the design's tuning curve (within 5 %); a dwell outside
    /// the curve's range is refused with the range.
    #[arg(long, value_parser = parse_speeds, conflicts_with = "speed_isi")]
    dwell: Option<PerNeuron<f64>>,
    /// Readout modulatory ISI: one value, or one per node separated by commas (radius).
    #[arg(long, default_value = "10", value_parser = parse_isis)]
    radius_isi: PerNeuron<u32>,
    /// Record WTA membrane voltages.
    #[arg(long)]
    record_voltages: bool,
    /// The paper's network as it is, without the handover inhibition (each rotation neuron
    /// inhibiting its own WTA node as it hands over): dwells shorter than about two T_ISI then
    /// hand over unreliably.
    #[arg(long)]
    no_handover_inhibition: bool,
    /// Write the job here instead of standard output.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Also write the design (JSON) here: what `s2 live --seqgen` needs for control inputs.
    #[arg(long)]
    spec: Option<PathBuf>,
}

#[derive(Args)]
pub(crate) struct DecodeArgs {
    /// Result file of `s2 run --out` (JSON).
    result: PathBuf,
    /// Number of WTA nodes (default: the size of the result's wta population).
    #[arg(long, short = 'n')]
    nodes: Option<u32>,
    /// Write the trajectory as CSV.
    #[arg(long)]
    csv: Option<PathBuf>,
    /// Write the trajectory as JSON.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Draw the polar trajectory (SVG).
    #[arg(long)]
    plot: Option<PathBuf>,
}

#[derive(Args)]
pub(crate) struct TuneArgs {
    #[command(flatten)]
    design: DesignArgs,
    /// Print the curve as JSON instead of a table.
    #[arg(long)]
    json: bool,
    /// Draw both curves (SVG).
    #[arg(long)]
    plot: Option<PathBuf>,
}

#[derive(Args)]
pub(crate) struct FitArgs {
    /// Target: circle, rose:PETALS, harmonic:K,A, or a CSV file with one radius per node
    /// (column `r`, or the last column).
    #[arg(long)]
    shape: String,
    #[command(flatten)]
    design: DesignArgs,
    /// Draw target (dashed) and achieved (solid) trajectories (SVG).
    #[arg(long)]
    plot: Option<PathBuf>,
}

fn parse_direction(text: &str) -> Result<Direction, String> {
    match text {
        "ascending" | "asc" => Ok(Direction::Ascending),
        "descending" | "desc" => Ok(Direction::Descending),
        "hold" => Ok(Direction::Hold),
        _ => Err(format!("{text:?} is not a direction (ascending, descending, hold)")),
    }
}

fn parse_switch(text: &str) -> Result<(u32, Direction), String> {
    let (step, direction) = text.split_once(':').ok_or("expected STEP:DIRECTION, e.g. 1000:descending")?;
    Ok((step.parse().map_err(|_| format!("{step:?} is not a step number"))?, parse_direction(direction)?))
}

fn parse_kick(text: &str) -> Result<(u32, u32), String> {
    let (step, node) = text.split_once(':').ok_or("expected STEP:NODE, e.g. 500:3")?;
    let number = |t: &str| t.trim().parse::<u32>().map_err(|_| format!("{t:?} is not a whole number"));
    Ok((number(step)?, number(node)?))
}

fn parse_speeds(text: &str) -> Result<PerNeuron<f64>, String> {
    let values: Result<Vec<f64>, _> = text.split(',').map(|v| v.trim().parse::<f64>()).collect();
    match values.map_err(|_| format!("{text:?}: expected a number or a comma-separated list"))? {
        one if one.len() == 1 => Ok(PerNeuron::Scalar(one[0])),
        many => Ok(PerNeuron::Each(many)),
    }
}

fn parse_isis(text: &str) -> Result<PerNeuron<u32>, String> {
    let values: Result<Vec<u32>, _> = text.split(',').map(|v| v.trim().parse::<u32>()).collect();
    match values.map_err(|_| format!("{text:?}: expected a whole number or a comma-separated list"))? {
        one if one.len() == 1 => Ok(PerNeuron::Scalar(one[0])),
        many => Ok(PerNeuron::Each(many)),
    }
}

impl DesignArgs {
    /// The flags as the engine's request.
    fn request(&self) -> SeqGenRequest {
        SeqGenRequest {
            nodes: self.nodes,
            t_isi: self.t_isi,
            theta: self.theta,
            eps: self.eps,
            steps: self.steps,
            kick: self.kick,
            kicks: self.kicks.clone(),
            direction: self.direction,
            switches: self.switches.clone(),
            speed_isi: Some(self.speed_isi.clone()).filter(|_| self.dwell.is_none()),
            dwell: self.dwell.clone(),
            radius_isi: self.radius_isi.clone(),
            record_voltages: self.record_voltages,
            handover_inhibition: !self.no_handover_inhibition,
        }
    }

    fn params(&self) -> SeqGenParams {
        self.request().base_params()
    }

    /// [`DesignArgs::params`] with `--dwell` turned into rotation ISIs through the design's
    /// tuning curve (one batch run).
    fn params_for_speed(&self) -> Result<SeqGenParams> {
        let params = self.request().params()?;
        if self.dwell.is_some() {
            eprintln!("rotation ISI per node for the wanted dwells: {:?}", params.control.speed_isi);
        }
        Ok(params)
    }
}

pub(crate) fn run(command: SeqGenCommand) -> Result<()> {
    match command {
        SeqGenCommand::Design(args) => design(&args),
        SeqGenCommand::Decode(args) => decode(&args),
        SeqGenCommand::Tune(args) => tune(&args),
        SeqGenCommand::Fit(args) => fit(&args),
    }
}

fn write_or_print(out: Option<&Path>, text: &str) -> Result<()> {
    if let Some(path) = out {
        std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))
    } else {
        say!("{text}");
        Ok(())
    }
}

fn design(args: &DesignArgs) -> Result<()> {
    let design = seqgen::design(&args.params_for_speed()?)?;
    let t = &design.tuning;
    eprintln!(
        "designed N={} T_ISI={}: T_ref={} w_ii={} alpha_ex={} w_inh={} w_acc={} w_handover={} theta_rot={} \
         rotation_refractory={} theta_readout={} (weights made for dwells down to {} steps)",
        args.nodes,
        args.t_isi,
        t.t_ref,
        t.w_self,
        t.alpha_ex,
        t.w_inh,
        t.w_accessory,
        t.w_handover,
        t.theta_rot,
        t.rotation_refractory,
        t.theta_readout,
        t.shortest_dwell
    );
    write_design(args, &design.job)
}

/// The designed job to `--out` (or standard output), and its design to `--spec` if asked.
fn write_design(args: &DesignArgs, job: &s2_proto::Job) -> Result<()> {
    if let Some(path) = &args.spec {
        let spec = serde_json::to_string_pretty(&args.params().design)?;
        std::fs::write(path, spec).with_context(|| format!("writing {}", path.display()))?;
    }
    write_or_print(args.out.as_deref(), &codec::to_json_pretty(job))
}

fn decode(args: &DecodeArgs) -> Result<()> {
    let result = read_result(&args.result)?;
    let nodes = match args.nodes {
        Some(n) => n,
        None => {
            seqgen::wta_nodes(&result).context("the result has no wta population; is it a sequence-generator run?")?
        }
    };
    let trajectory = seqgen::decode(&result, nodes, None)?;
    let dwell: Vec<f64> = trajectory.dwell_per_node.iter().flatten().copied().collect();
    say!(
        "{} dwells, rotation {:?}, mean dwell {}, rotation period {}, max readout rate {:.4}/step",
        trajectory.dwells.len(),
        trajectory.rotation,
        if dwell.is_empty() {
            "-".to_string()
        } else {
            format!("{:.2} steps", dwell.iter().sum::<f64>() / dwell.len() as f64)
        },
        trajectory.rotation_period.map_or("-".into(), |p| format!("{p:.1} steps")),
        trajectory.max_rate
    );
    if let Some(path) = &args.csv {
        std::fs::write(path, trajectory.to_csv()).with_context(|| format!("writing {}", path.display()))?;
    }
    if let Some(path) = &args.json {
        std::fs::write(path, codec::to_json_pretty(&trajectory))
            .with_context(|| format!("writing {}", path.display()))?;
    }
    if let Some(path) = &args.plot {
        // Complete dwells only: the first and last are cut by the run, their radius too young.
        let shown: Vec<_> =
            trajectory.points.iter().zip(&trajectory.dwells).filter(|(_, d)| d.complete).map(|(p, _)| p).collect();
        let achieved: Vec<(f64, f64)> = shown.iter().map(|p| (p.phi, p.r)).collect();
        let steps: Vec<u32> = shown.iter().map(|p| p.step_start).collect();
        plot::write(path, &plot::polar(&result.job_name, None, &achieved, Some(&steps)))?;
    }
    Ok(())
}

fn tune(args: &TuneArgs) -> Result<()> {
    let curve = seqgen::tuning_curves(&args.design.params())?;
    if args.json {
        say!("{}", codec::to_json(&curve));
    } else {
        say!("{:>4} {:>10} {:>13} {:>8}", "isi", "dwell", "readout/step", "clean");
        for p in &curve {
            let dwell = p.dwell.map_or("-".into(), |d| format!("{d:.1}"));
            let rate = p.readout_rate.map_or("-".into(), |r| format!("{r:.4}"));
            say!("{:>4} {dwell:>10} {rate:>13} {:>8}", p.isi, if p.clean_rotation { "yes" } else { "no" });
        }
        if let Some(shape) = seqgen::dwell_shape(&curve) {
            eprintln!(
                "dwell ≈ {:.2} + {:.3}·e^({:.4}·isi), RMS residual {:.1} %; a pure exponential e^({:.4}·isi) leaves {:.1} %",
                shape.offset,
                shape.scale,
                shape.rate,
                100.0 * shape.residual,
                shape.pure_rate,
                100.0 * shape.pure_residual
            );
        }
        if let Some(p) = curve.iter().find(|p| !p.clean_rotation) {
            eprintln!("warning: the rotation is not clean at ISI {} (and maybe others): see the clean column", p.isi);
        }
    }
    if let Some(path) = &args.plot {
        plot::write(path, &plot::tuning_curves(&curve))?;
    }
    Ok(())
}

/// Radii per node from a CSV file: the column `r`, or the last column; a header line is optional.
fn radii_from_csv(path: &Path) -> Result<Vec<f64>> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let mut lines = text.lines().filter(|l| !l.trim().is_empty()).peekable();
    let mut column = None;
    if let Some(header) = lines.peek() {
        if header.split(',').any(|c| c.trim().parse::<f64>().is_err()) {
            column = header.split(',').position(|c| c.trim() == "r");
            lines.next();
        }
    }
    lines
        .enumerate()
        .map(|(i, line)| {
            let cells: Vec<&str> = line.split(',').collect();
            let cell = column.map_or(cells.last(), |c| cells.get(c)).copied().unwrap_or("");
            cell.trim()
                .parse::<f64>()
                .with_context(|| format!("{}: row {}: {cell:?} is not a number", path.display(), i + 1))
        })
        .collect()
}

fn fit(args: &FitArgs) -> Result<()> {
    let params = args.design.params_for_speed()?;
    let shape = if Path::new(&args.shape).is_file() {
        Shape::PerNode(radii_from_csv(Path::new(&args.shape))?)
    } else {
        Shape::parse(&args.shape).map_err(anyhow::Error::msg)?
    };
    let targets = shape.targets(params.design.nodes).map_err(anyhow::Error::msg)?;
    let started = std::time::Instant::now();
    let fit = seqgen::fit(&params, &targets)?;
    let elapsed = started.elapsed();
    // Notes to standard error: standard output may be the job (`s2 seqgen fit … | s2 run -`).
    eprintln!(
        "shape {}: MSE {:.5} over {} nodes (batch of 45 copies, {:.0} ms)",
        args.shape,
        fit.mse,
        params.design.nodes,
        elapsed.as_secs_f64() * 1e3
    );
    eprintln!("readout ISI per node: {:?}", fit.isis);
    let design = seqgen::design(&fit.apply(&params))?;
    write_design(&args.design, &design.job)?;
    if let Some(path) = &args.plot {
        let phi = |i: usize| std::f64::consts::TAU * i as f64 / params.design.nodes as f64;
        let target: Vec<(f64, f64)> = fit.targets.iter().enumerate().map(|(i, &r)| (phi(i), r)).collect();
        let achieved: Vec<(f64, f64)> = fit.achieved.iter().enumerate().map(|(i, &r)| (phi(i), r)).collect();
        let title = format!("fit {} — N={}, MSE {:.4}", args.shape, params.design.nodes, fit.mse);
        plot::write(path, &plot::polar(&title, Some(&target), &achieved, None))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Flags {
        #[command(flatten)]
        design: DesignArgs,
    }

    #[test]
    fn the_flags_defaults_are_the_engines() {
        let flags = Flags::parse_from(["s2"]);
        assert_eq!(flags.design.params(), SeqGenRequest::default().base_params());
        let flags = Flags::parse_from(["s2", "--dwell", "30", "--switch", "500:hold"]);
        let request = flags.design.request();
        assert_eq!((request.speed_isi, request.dwell), (None, Some(PerNeuron::Scalar(30.0))));
        assert_eq!(request.switches, [(500, Direction::Hold)]);
    }
}
