//! The PE program's instruction budget per operation on the Cortex-M4F: small jobs, each built
//! so that one PE's costs isolate one term, run on the traced emulated board and replayed on
//! QEMU's mps2-an386 (checked bit for bit against the native run). A PE's tick is its fixed cost,
//! its neurons' updates, the spikes it sends and the voltages it records; a received spike is the
//! population-table look-up and the synapses it reaches. Hardware-layer calls count at the
//! chip's cost (`m4::HAL_SEND_INSTRUCTIONS`, `m4::HAL_DMA_INSTRUCTIONS`), not the harness's.
//!
//! `cargo bench -p s2-board --bench budget` (needs gcc-arm-none-eabi, libnewlib-arm-none-eabi,
//! qemu-system-arm, make)

use s2_board::cache::ImageCache;
use s2_board::firmware::{Event, PeTrace};
use s2_board::host::run_job;
use s2_board::m4::{Firmware, M4Run};
use s2_board::mapper::{map, MapOptions};
use s2_board::server::{spawn, Faults};
use s2_board::transceiver::Transceiver;
use s2_engine::testgen::busy_params;
use s2_proto::{
    AllToAll, Connector, Generator, Job, Limits, Model, Network, Params, PerNeuron, Periodic, Poisson, Population,
    Projection, Receptor, Record, RingShift, RunSettings, Segment, SourceStimulus, Synapse, VoltageRecord,
    WeightFormat, Weighted,
};
use std::time::Duration;

const STEPS: u32 = 200;
const SOURCES: u32 = 200;

/// Each population on a PE of its own, in population order.
fn options() -> MapOptions {
    MapOptions { spread: false, max_neurons_per_pe: 256, ..MapOptions::default() }
}

fn population(name: &str, size: u32, model: Model, params: Params, voltages: bool) -> Population {
    let voltages = if voltages { VoltageRecord::All } else { VoltageRecord::None };
    Population { name: name.into(), size, model, params, record: Record { spikes: true, voltages } }
}

fn job(populations: Vec<Population>, projections: Vec<Projection>, stimulus: Vec<SourceStimulus>) -> Job {
    Job {
        format: s2_proto::FORMAT_VERSION,
        name: "budget".into(),
        network: Network { populations, projections },
        stimulus,
        run: RunSettings { steps: STEPS, batch_steps: STEPS },
        placement: Vec::new(),
        currents: Vec::new(),
    }
}

/// What each PE of a replayed job cost: mean instructions per tick and per received packet.
struct Costs {
    ticks: Vec<f64>,
    packets: Vec<Option<f64>>,
}

fn costs(firmware: &Firmware, job: &Job) -> Costs {
    let valid = s2_proto::validate(job, &Limits::default()).unwrap_or_else(|e| panic!("{e}"));
    let mapping = map(&valid, &options()).unwrap();
    assert_eq!(mapping.images.len(), job.network.populations.len(), "one PE per population");
    let board = spawn("127.0.0.1:0".parse().unwrap(), Faults::default()).unwrap();
    board.record_traces();
    let mut transceiver = Transceiver::open(board.addr()).unwrap();
    run_job(&mut transceiver, &mut ImageCache::default(), &valid, &options(), None, &mut |_| {}).unwrap();
    let traces: Vec<PeTrace> = board.take_traces();
    let replay: M4Run = firmware.run(&traces, Duration::from_secs(300)).unwrap();
    assert_eq!(replay.first_difference(&traces), None, "the Arm build differs");
    let mean = |trace: &PeTrace, pe: usize, kind: fn(&Event) -> bool| {
        let costs: Vec<u64> =
            trace.events.iter().zip(&replay.pes[pe].instructions).filter(|(e, _)| kind(e)).map(|(_, &c)| c).collect();
        (!costs.is_empty()).then(|| costs.iter().sum::<u64>() as f64 / costs.len() as f64)
    };
    Costs {
        ticks: traces.iter().enumerate().map(|(pe, t)| mean(t, pe, |e| *e == Event::Tick).unwrap()).collect(),
        packets: traces.iter().enumerate().map(|(pe, t)| mean(t, pe, |e| matches!(e, Event::Packet(_)))).collect(),
    }
}

/// A silent lif population: no bias, so it never spikes of itself.
fn quiet() -> Params {
    Params { theta: 1.0.into(), beta: 0.875.into(), alpha_exc: 0.5.into(), ..Params::default() }
}

/// Sources firing at random, a quarter of them each step.
fn poisson(name: &str) -> SourceStimulus {
    SourceStimulus {
        population: name.into(),
        generators: vec![Generator::Poisson(Poisson { p: PerNeuron::Scalar(0.25), seed: 3, start: 0, stop: None })],
    }
}

/// A post PE's mean instructions per received spike with `connector` from `SOURCES` Poisson sources.
fn per_packet(firmware: &Firmware, connector: Connector, weights: WeightFormat) -> f64 {
    let populations = vec![
        population("in", SOURCES, Model::SpikeSource, Params::default(), false),
        population("out", SOURCES, Model::Lif, quiet(), false),
    ];
    let projection = Projection { pre: "in".into(), post: "out".into(), receptor: Receptor::Exc, connector, weights };
    costs(firmware, &job(populations, vec![projection], vec![poisson("in")])).packets[1].unwrap()
}

/// A list connector with `per_row` synapses from every source, onto neurons spread over the post.
fn list(per_row: u32) -> Connector {
    Connector::List(
        (0..SOURCES)
            .flat_map(|pre| {
                (0..per_row).map(move |k| Synapse { pre, post: (pre * 7 + k * 13) % SOURCES, weight: 1, delay: k % 8 })
            })
            .collect(),
    )
}

fn main() {
    let dir = std::env::temp_dir().join(format!("s2gate-budget-bench-{}", std::process::id()));
    let firmware = Firmware::build(&dir).unwrap_or_else(|e| panic!("{e}"));
    let row = |what: &str, instructions: f64, how: &str| println!("{what:<44} {instructions:>8.1}  {how}");
    println!("{:<44} {:>8}  how it is measured", "operation", "instr.");

    // Ticks of 50 and 200 neurons of each model: the slope is a neuron's update, the intercept
    // the PE's fixed cost per tick.
    let (small, large) = (50u32, 200u32);
    let mut fixed = Vec::new();
    for model in Model::ALL {
        let params = if model == Model::SpikeSource { Params::default() } else { busy_params(model) };
        let populations =
            vec![population("a", small, model, params.clone(), false), population("b", large, model, params, false)];
        let stimulus: Vec<SourceStimulus> = match model {
            Model::SpikeSource => vec![poisson("a"), poisson("b")],
            _ => Vec::new(),
        };
        let ticks = costs(&firmware, &job(populations, Vec::new(), stimulus)).ticks;
        let per = (ticks[1] - ticks[0]) / (large - small) as f64;
        fixed.push(ticks[0] - per * small as f64);
        let what = match model {
            Model::SpikeSource => "a source of a Poisson program, per tick".to_string(),
            _ => format!("a {} neuron update (busy)", model.name()),
        };
        row(&what, per, "slope of a PE's tick over 50 and 200 neurons");
    }
    // Periodic sources every tenth step, at phases of their own and at one phase for all (every
    // source firing in the same ticks), and silenced (ISI 0).
    let periodic = |name: &str, isi: u32, phase: PerNeuron<u32>| SourceStimulus {
        population: name.into(),
        generators: vec![Generator::Periodic(Periodic { isi: PerNeuron::Scalar(isi), phase, start: 0, stop: None })],
    };
    let own_phases = || PerNeuron::Each((0..large).map(|i| i % 10).collect());
    let populations = ["a", "b", "c", "d", "e"]
        .map(|name| population(name, large, Model::SpikeSource, Params::default(), false))
        .to_vec();
    let stimulus = vec![
        periodic("a", 10, own_phases()),
        periodic("c", 0, own_phases()),
        periodic("d", 10, PerNeuron::Scalar(0)),
        periodic("e", 0, PerNeuron::Scalar(0)),
    ];
    let ticks = costs(&firmware, &job(populations, Vec::new(), stimulus)).ticks;
    row(
        "a source of a periodic program, per tick",
        (ticks[2] - ticks[1]) / large as f64,
        "200 silenced periodic sources against 200 without a program",
    );
    row(
        "  and per spike it sends",
        (ticks[0] - ticks[2]) * 10.0 / large as f64,
        "200 sources firing every tenth step against 200 silenced",
    );
    row(
        "a source of a one-phase periodic program",
        (ticks[4] - ticks[1]) / large as f64,
        "the same, every source at phase 0: 200 silenced against none",
    );
    row("  and per spike it sends", (ticks[3] - ticks[4]) * 10.0 / large as f64, "200 firing against 200 silenced");
    // A schedule's segments: 1 and 16 over the run.
    let schedule = |name: &str, segments: u32| SourceStimulus {
        population: name.into(),
        generators: vec![Generator::Schedule(
            (0..segments)
                .map(|k| Segment {
                    from: k * STEPS / segments,
                    to: (k + 1) * STEPS / segments,
                    isi: PerNeuron::Scalar(1000),
                    phase: PerNeuron::Scalar(0),
                })
                .collect(),
        )],
    };
    let populations = vec![
        population("a", large, Model::SpikeSource, Params::default(), false),
        population("b", large, Model::SpikeSource, Params::default(), false),
    ];
    let stimulus = vec![schedule("a", 1), schedule("b", 16)];
    let ticks = costs(&firmware, &job(populations, Vec::new(), stimulus)).ticks;
    row("a segment of a periodic program, per tick", (ticks[1] - ticks[0]) / 15.0, "16 segments against 1");
    let (least, most) = fixed.iter().fold((f64::MAX, f64::MIN), |(l, m), &f| (l.min(f), m.max(f)));
    row("a PE's fixed cost per tick (least)", least, &format!("intercept of the same fits (up to {most:.0})"));

    // A silent lif neuron, and one spiking every step: the difference is a spike's reset and send.
    let ticks = |bias: f32, voltages: bool| {
        let params = Params { bias: bias.into(), ..quiet() };
        costs(&firmware, &job(vec![population("a", large, Model::Lif, params, voltages)], Vec::new(), Vec::new())).ticks
            [0]
    };
    let (silent, firing, recorded) = (ticks(0.0, false), ticks(2.0, false), ticks(0.0, true));
    row(
        "a lif neuron update (silent)",
        (silent - least) / large as f64,
        "200 neurons without input, less the fixed cost",
    );
    row(
        "a spike emitted (reset, bit, send)",
        (firing - silent) / large as f64,
        "200 neurons spiking every step against silent",
    );
    row("a recorded voltage", (recorded - silent) / large as f64, "200 neurons recorded against not");

    // Received spikes, by the connector that carries them.
    let weighted = Weighted { weight: 1, delay: 2 };
    row(
        "a received spike, one_to_one",
        per_packet(&firmware, Connector::OneToOne(weighted), WeightFormat::Int8),
        "one synaptic event, from the last packet's PE",
    );
    // Eight sources of one neuron, each on its own PE, firing every step onto one neuron: each
    // spike comes from another PE than the last, so each searches the population table.
    let senders: Vec<String> = (0..8).map(|k| format!("in{k}")).collect();
    let mut populations: Vec<Population> =
        senders.iter().map(|name| population(name, 1, Model::SpikeSource, Params::default(), false)).collect();
    populations.push(population("out", 1, Model::Lif, quiet(), false));
    let projections = senders
        .iter()
        .map(|name| Projection {
            pre: name.clone(),
            post: "out".into(),
            receptor: Receptor::Exc,
            connector: Connector::OneToOne(weighted),
            weights: WeightFormat::Int8,
        })
        .collect();
    let every_step = senders
        .iter()
        .map(|name| SourceStimulus {
            population: name.clone(),
            generators: vec![Generator::Periodic(Periodic {
                isi: PerNeuron::Scalar(1),
                phase: PerNeuron::Scalar(0),
                start: 0,
                stop: None,
            })],
        })
        .collect();
    row(
        "a received spike, one_to_one, another PE's",
        costs(&firmware, &job(populations, projections, every_step)).packets[8].unwrap(),
        "8 senders in turn: the table's search of 8 entries, then the same",
    );
    let shift = RingShift { offset: 3, weight: 1, delay: 2 };
    row(
        "a received spike, ring_shift",
        per_packet(&firmware, Connector::RingShift(shift), WeightFormat::Int8),
        "one synaptic event",
    );
    let all = AllToAll { weight: 1, delay: 2, allow_self: false };
    let broadcast = per_packet(&firmware, Connector::AllToAll(all), WeightFormat::Int8);
    row(
        "a received spike, all_to_all",
        broadcast,
        &format!(
            "{SOURCES} synaptic events: {:.2} each, and the tick's one add per neuron",
            broadcast / SOURCES as f64
        ),
    );
    for weights in [WeightFormat::Int8, WeightFormat::Int21] {
        let (one, sixteen) = (per_packet(&firmware, list(1), weights), per_packet(&firmware, list(16), weights));
        let per_synapse = (sixteen - one) / 15.0;
        let name = format!("{weights:?}").to_lowercase();
        row(&format!("a received spike, list ({name}), the row"), one - per_synapse, "rows of 1 and of 16 synapses");
        row(&format!("  and per synaptic event of its row ({name})"), per_synapse, "the slope between them");
    }
    let _ = std::fs::remove_dir_all(&dir);
}
