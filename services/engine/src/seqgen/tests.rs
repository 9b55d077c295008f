//! The paper's claims about the sequence generator, each as a test that can fail, for several N
//! and T_ISI.

use super::*;
use crate::{run, FastEngine};
use s2_proto::{Limits, RunResult};

const SIZES: [u32; 3] = [5, 16, 64];
const T_ISIS: [u32; 3] = [5, 10, 20];

fn params(nodes: u32, t_isi: u32, steps: u32) -> SeqGenParams {
    let mut params = SeqGenParams::sized(nodes, steps);
    params.design.t_isi = t_isi;
    // Dwells of a few T_ISI, as in the paper's figures.
    params.control.speed_isi = ((t_isi * 8 / 5).max(20) as f64).into();
    params
}

fn simulate(params: &SeqGenParams) -> RunResult {
    let job = design(params).expect("valid parameters").job;
    run(&mut FastEngine::new(&s2_proto::validate(&job, &Limits::default()).unwrap()), &job)
}

fn wta_spikes(result: &RunResult) -> Vec<(u32, u32)> {
    result.spikes().filter(|s| s.population == 0).map(|s| (s.step, s.neuron)).collect()
}

/// Node transitions (+1, −1 mod N, or other) of the complete dwells after `from`.
fn transitions(trajectory: &Trajectory, from: u32) -> Vec<i64> {
    let n = trajectory.nodes as i64;
    trajectory
        .dwells
        .windows(2)
        .filter(|w| w[0].start >= from)
        .map(|w| {
            let delta = (w[1].node as i64 - w[0].node as i64).rem_euclid(n);
            if delta == n - 1 {
                -1
            } else {
                delta
            }
        })
        .collect()
}

#[test]
fn self_excitation_fires_forever_at_exactly_t_isi() {
    for t_isi in T_ISIS {
        for nodes in SIZES {
            let mut p = params(nodes, t_isi, 3000);
            p.control.direction = Direction::Hold;
            p.control.kicks = vec![(0, nodes / 2)];
            let spikes = wta_spikes(&simulate(&p));
            let expected: Vec<(u32, u32)> = (1..3000).step_by(t_isi as usize).map(|s| (s, nodes / 2)).collect();
            assert_eq!(spikes, expected, "N={nodes} T_ISI={t_isi}");
        }
    }
}

#[test]
fn winner_take_all_keeps_one_node_and_hands_over_on_a_kick() {
    for t_isi in T_ISIS {
        for nodes in SIZES {
            let (first, second, switch) = (1, nodes - 2, 700);
            let mut p = params(nodes, t_isi, 1500);
            p.control.direction = Direction::Hold;
            p.control.kicks = vec![(0, first), (switch, second)];
            let spikes = wta_spikes(&simulate(&p));
            // Every window of T_ISI steps holds spikes of one node only, except around the kick.
            for start in 0..1500 - t_isi {
                if (switch.saturating_sub(t_isi)..=switch + 1).contains(&start) {
                    continue;
                }
                let mut active: Vec<u32> =
                    spikes.iter().filter(|(s, _)| (start..start + t_isi).contains(s)).map(|&(_, n)| n).collect();
                active.dedup();
                assert!(active.len() <= 1, "N={nodes} T_ISI={t_isi} window at {start}: {active:?}");
            }
            let before: Vec<u32> = spikes.iter().filter(|(s, _)| *s < switch).map(|&(_, n)| n).collect();
            let after: Vec<u32> = spikes.iter().filter(|(s, _)| *s > switch + 1).map(|&(_, n)| n).collect();
            assert!(before.iter().all(|&n| n == first) && before.len() > 10, "N={nodes} T_ISI={t_isi}");
            assert!(after.iter().all(|&n| n == second) && after.len() > 10, "N={nodes} T_ISI={t_isi}");
        }
    }
}

#[test]
fn constant_drive_rotates_one_node_per_dwell_in_its_direction() {
    for t_isi in T_ISIS {
        for nodes in SIZES {
            for (direction, step) in [(Direction::Ascending, 1), (Direction::Descending, -1)] {
                let mut p = params(nodes, t_isi, 5000);
                p.control.direction = direction;
                let trajectory = decode(&simulate(&p), nodes, None).unwrap();
                let moves = transitions(&trajectory, 0);
                assert!(moves.len() > 20, "N={nodes} T_ISI={t_isi}: only {} handovers", moves.len());
                assert!(moves.iter().all(|&m| m == step), "N={nodes} T_ISI={t_isi} {direction:?}: {moves:?}");
            }
        }
    }
}

#[test]
fn switching_the_drive_stops_then_reverses_the_rotation() {
    for t_isi in T_ISIS {
        for nodes in SIZES {
            let switch = 3000;
            let mut p = params(nodes, t_isi, 6000);
            p.control.direction_changes = vec![(switch, Direction::Descending)];
            let trajectory = decode(&simulate(&p), nodes, None).unwrap();
            let moves = transitions(&trajectory, 0);
            let reversal = moves.iter().position(|&m| m == -1).expect("the rotation reverses");
            assert!(moves[..reversal].iter().all(|&m| m == 1), "N={nodes} T_ISI={t_isi}: {moves:?}");
            // At the turn both rotation neurons of the waiting node may fire close together
            // (both gains are moderate then): at most one extra handover, then a clean reversal.
            let settled = reversal + 2;
            assert!(
                moves[reversal..settled].iter().filter(|&&m| m != -1).count() <= 1,
                "N={nodes} T_ISI={t_isi}: {moves:?}"
            );
            assert!(moves[settled..].iter().all(|&m| m == -1), "N={nodes} T_ISI={t_isi}: {moves:?}");
            assert!(moves.len() - reversal > 10, "N={nodes} T_ISI={t_isi}: too few handovers after the switch");
            // The drives' gains change slowly (alpha 0.99): the node in charge when the reversal
            // comes holds for longer than any dwell before the switch (the rotation stops), and
            // the reversal comes after the switch, not before.
            let turning = &trajectory.dwells[reversal];
            assert!(turning.end > switch, "N={nodes} T_ISI={t_isi}: reversed before the switch");
            let longest_before =
                trajectory.dwells[1..reversal].iter().filter(|d| d.end <= switch).map(Dwell::len).max();
            assert!(turning.len() > longest_before.unwrap(), "N={nodes} T_ISI={t_isi}: no stop at the switch");
        }
    }
}

fn mean_dwell(trajectory: &Trajectory) -> f64 {
    let dwells: Vec<f64> = trajectory.dwell_per_node.iter().flatten().copied().collect();
    dwells.iter().sum::<f64>() / dwells.len() as f64
}

/// The tuning curves of the paper's grid at `t_isi` with `nodes` nodes, the handover
/// inhibition as `handover`.
fn curve(nodes: u32, t_isi: u32, handover: bool) -> Vec<CurvePoint> {
    let mut p = params(nodes, t_isi, 2000);
    p.design.handover_inhibition = handover;
    tuning_curves(&p).unwrap()
}

#[test]
fn the_dwell_is_strictly_monotonic_in_the_rotation_isi_and_clean_over_the_whole_grid() {
    for (nodes, t_isi) in [(16, 5), (16, 10), (16, 20), (5, 5), (5, 10), (5, 20), (64, 10)] {
        let curve = curve(nodes, t_isi, true);
        let shown: Vec<String> =
            curve.iter().map(|p| format!("{}:{:?}{}", p.isi, p.dwell, ["!", ""][p.clean_rotation as usize])).collect();
        assert!(curve.iter().all(|p| p.clean_rotation && p.dwell.is_some()), "N={nodes} T_ISI={t_isi}: {shown:?}");
        for pair in curve.windows(2) {
            assert!(pair[1].dwell > pair[0].dwell, "N={nodes} T_ISI={t_isi}: dwell not strictly monotonic: {shown:?}");
        }
        let (fastest, slowest) = (curve[0].dwell.unwrap(), curve.last().unwrap().dwell.unwrap());
        assert!(slowest > 4.0 * fastest, "N={nodes} T_ISI={t_isi}: speed barely changes: {shown:?}");
    }
}

#[test]
fn the_dwell_curve_grows_like_an_offset_exponential_close_to_a_line() {
    // The paper calls the ISI relation roughly exponential. Our dwells grow by nearly the same
    // steps per ISI: an offset exponential fits within a few per cent with a small rate, a pure
    // exponential leaves more than twice that.
    for t_isi in T_ISIS {
        let shape = dwell_shape(&curve(16, t_isi, true)).unwrap();
        assert!(shape.residual < 0.06 && shape.rate > 0.0 && shape.scale > 0.0, "T_ISI={t_isi}: {shape:?}");
        assert!(shape.pure_residual > 2.0 * shape.residual, "T_ISI={t_isi}: {shape:?}");
    }
}

#[test]
fn the_clean_flag_tells_failed_handovers_without_the_handover_inhibition() {
    // The paper's network alone at T_ISI 20: the fast drives make dwells shorter than T_ISI,
    // where the old node may fire once more after the handover.
    let curve = curve(16, 20, false);
    let unclean: Vec<u32> = curve.iter().filter(|p| !p.clean_rotation).map(|p| p.isi).collect();
    assert!((8..=12).all(|isi| unclean.contains(&isi)), "unclean at {unclean:?}");
}

#[test]
fn a_run_is_clean_only_with_every_handover_forward_no_stall_and_a_live_wta_at_the_end() {
    let dwell = |node, start, end| Dwell { node, start, end, readout_spikes: 0, complete: true };
    let trajectory = |dwells: Vec<Dwell>| {
        let mut dwells = dwells;
        dwells.last_mut().unwrap().complete = false;
        Trajectory {
            nodes: 4,
            dwells,
            max_rate: 0.0,
            points: Vec::new(),
            rotation: Rotation::Ascending,
            dwell_per_node: Vec::new(),
            rotation_period: None,
        }
    };
    let control = Control::default();
    let forward = trajectory(vec![dwell(0, 0, 20), dwell(1, 20, 40), dwell(2, 40, 60), dwell(3, 60, 70)]);
    assert!(tune::clean(&forward, &control, 10, 70, Some(65)));
    // The WTA died 30 steps before the end.
    assert!(!tune::clean(&forward, &control, 10, 100, Some(65)));
    // A backward handover, and a node that held for the rest of the run.
    let backward = trajectory(vec![dwell(0, 0, 20), dwell(1, 20, 40), dwell(0, 40, 60), dwell(1, 60, 70)]);
    assert!(!tune::clean(&backward, &control, 10, 70, Some(65)));
    let stalled = trajectory(vec![dwell(0, 0, 20), dwell(1, 20, 40), dwell(2, 40, 60), dwell(3, 60, 200)]);
    assert!(!tune::clean(&stalled, &control, 10, 200, Some(195)));
}

#[test]
fn per_node_speed_gives_per_node_dwell() {
    for t_isi in T_ISIS {
        for nodes in [16, 64] {
            let (fast, slow) = (ISI_GRID.start as f64, (ISI_GRID.end - 1) as f64);
            let mut p = params(nodes, t_isi, 12_000);
            p.control.speed_isi =
                PerNeuron::Each((0..nodes).map(|i| if i < nodes / 2 { fast } else { slow }).collect());
            let trajectory = decode(&simulate(&p), nodes, None).unwrap();
            let dwell = |range: std::ops::Range<u32>| {
                let values: Vec<f64> = range.filter_map(|i| trajectory.dwell_per_node[i as usize]).collect();
                assert!(!values.is_empty(), "N={nodes} T_ISI={t_isi}: no complete dwell");
                values.iter().sum::<f64>() / values.len() as f64
            };
            // Node i's dwell is set by rotation neuron i: the first half is fast, the second slow.
            let (fast_dwell, slow_dwell) = (dwell(0..nodes / 2), dwell(nodes / 2..nodes));
            assert!(slow_dwell > 1.5 * fast_dwell, "N={nodes} T_ISI={t_isi}: {fast_dwell} vs {slow_dwell}");
            assert!(transitions(&trajectory, 0).iter().all(|&m| m == 1), "N={nodes} T_ISI={t_isi}");
        }
    }
}

#[test]
fn readout_rate_falls_with_its_isi_and_leaves_the_wta_untouched() {
    for t_isi in T_ISIS {
        for nodes in SIZES {
            let mut p = params(nodes, t_isi, 4000);
            let mut rates = Vec::new();
            let mut reference_wta = None;
            for isi in [5, 10, 20, 40] {
                p.control.radius_isi = isi.into();
                let result = simulate(&p);
                let wta = wta_spikes(&result);
                // Decoupling: the WTA spike train is bit-identical whatever the readout does.
                assert_eq!(reference_wta.get_or_insert_with(|| wta.clone()), &wta, "N={nodes} T_ISI={t_isi}");
                let trajectory = decode(&result, nodes, None).unwrap();
                let per_node: Vec<f64> = trajectory.rate_per_node().into_iter().flatten().collect();
                rates.push(per_node.iter().sum::<f64>() / per_node.len() as f64);
            }
            for pair in rates.windows(2) {
                assert!(pair[1] < pair[0], "N={nodes} T_ISI={t_isi}: readout rate not falling: {rates:?}");
            }
        }
    }
}

/// MSE bound of the one-shot fit, stated from measurement: at N = 32, T_ISI = 10 the fit reaches
/// 0.0013 for rose:5 and 0.0005 for harmonic:3,0.5; other sizes stay below 0.005.
const FIT_MSE_BOUND: f64 = 0.005;

#[test]
fn one_shot_fit_reaches_the_target_shapes() {
    for nodes in [16, 32, 64] {
        // Warm-up plus two revolutions at the default speed (dwell ≈ 33 steps).
        let p = SeqGenParams::sized(nodes, 800 + 2 * 40 * nodes);
        for shape in [Shape::Rose { petals: 5 }, Shape::Harmonic { k: 3, a: 0.5 }] {
            let targets = shape.targets(nodes).unwrap();
            let fitted = fit(&p, &targets).unwrap();
            assert!(fitted.mse < FIT_MSE_BOUND, "N={nodes} {shape:?}: MSE {}", fitted.mse);
            // The fitted job reproduces the radii the batch predicted (the readout is decoupled).
            let mut job_params = p.clone();
            job_params.control.radius_isi = PerNeuron::Each(fitted.isis.clone());
            let trajectory = tune_decode(&job_params, fitted.max_rate);
            for (node, (&predicted, achieved)) in fitted.achieved.iter().zip(trajectory).enumerate() {
                let achieved = achieved.expect("every node dwells after warm-up");
                assert!((predicted - achieved).abs() < 1e-12, "N={nodes} node {node}: {predicted} vs {achieved}");
            }
        }
    }
}

/// Per-node radius of one run, normalised by `max_rate`, dwells after warm-up only.
fn tune_decode(params: &SeqGenParams, max_rate: f64) -> Vec<Option<f64>> {
    let mut trajectory = decode(&simulate(params), params.design.nodes, Some(max_rate)).unwrap();
    let warmup = warmup_steps(params);
    trajectory.dwells.iter_mut().for_each(|d| d.complete &= d.start >= warmup);
    trajectory.rate_per_node().into_iter().map(|r| r.map(|r| r / max_rate)).collect()
}

#[test]
fn a_design_whose_rotation_neurons_never_fire_is_refused_naming_the_parameter() {
    let mut p = SeqGenParams::sized(5, 100);
    (p.design.beta_rot, p.design.alpha_gain) = (0.999_999, 0.0);
    let error = design(&p).unwrap_err().to_string();
    assert!(error.starts_with("beta_rot: 0.999999: even the fastest drive"), "{error}");
}

#[test]
fn a_design_past_the_job_formats_limits_is_refused_before_it_is_made() {
    let error = design(&SeqGenParams::sized(1 << 30, 100)).unwrap_err().to_string();
    assert!(error.starts_with("nodes: at most 524288 nodes"), "{error}");
    let error = design(&SeqGenParams::sized(16, u32::MAX)).unwrap_err().to_string();
    assert!(error.starts_with("steps: at most 10000000 steps"), "{error}");
}

#[test]
fn tuning_rules_fail_clearly_outside_int8() {
    let mut p = SeqGenParams::default();
    p.design.theta = 200.0;
    let error = design(&p).unwrap_err().to_string();
    assert!(error.contains("w_ii = ceil(theta + eps)") && error.contains("int8"), "{error}");
    p.design = SeqGenParams::default().design;
    p.design.t_isi = 1;
    assert!(design(&p).unwrap_err().to_string().starts_with("t_isi:"));
}

#[test]
fn designed_jobs_keep_structured_connectors_at_large_n() {
    let job = design(&SeqGenParams::sized(65_536, 10)).unwrap().job;
    assert!(job.network.projections.iter().all(|p| !matches!(p.connector, s2_proto::Connector::List(_))));
    assert!(s2_proto::codec::to_postcard(&job).len() < 4096, "the job stays small however large N is");
}

/// Applies timed live inputs as a live job would, just before their step.
struct Timed(Vec<s2_proto::live::Applied>);

impl crate::Observer for Timed {
    fn before_step(&mut self, step: u32, engine: &mut dyn crate::Engine) {
        for applied in self.0.iter().filter(|a| a.step == step) {
            engine.apply(applied).unwrap();
        }
    }
}

/// Run `params`' design live, sending `control` at `at` through the tuning curves.
fn live_run(params: &SeqGenParams, at: u32, control: s2_proto::live::SeqGenControl) -> RunResult {
    let job = design(params).unwrap().job;
    let mut live = LiveControl::new(&params.design, &job).unwrap();
    let inputs =
        live.translate(at, &control).unwrap().into_iter().map(|input| s2_proto::live::Applied { step: at, input });
    let mut timed = Timed(inputs.collect());
    crate::run_with(
        &mut FastEngine::new(&s2_proto::validate(&job, &Limits::default()).unwrap()),
        &job,
        job.run.steps,
        &mut timed,
    )
}

#[test]
fn a_live_direction_message_reverses_the_rotation_within_a_few_dwells() {
    use s2_proto::live::{SeqGenControl, SeqGenDirection};
    for nodes in [5, 16] {
        let (switch, p) = (3000, params(nodes, 10, 6000));
        let control = SeqGenControl { direction: Some(SeqGenDirection::Descending), ..SeqGenControl::default() };
        let trajectory = decode(&live_run(&p, switch, control), nodes, None).unwrap();
        let moves = transitions(&trajectory, 0);
        let reversal = moves.iter().position(|&m| m == -1).expect("the rotation reverses");
        assert!(moves[..reversal].iter().all(|&m| m == 1), "N={nodes}: {moves:?}");
        assert!(moves[reversal + 2..].iter().all(|&m| m == -1), "N={nodes}: {moves:?}");
        // Bounded: the turn comes within four dwells' time of the message.
        let dwell = mean_dwell(&trajectory);
        let turned = trajectory.dwells[reversal + 1].start;
        assert!(turned > switch && ((turned - switch) as f64) < 4.0 * dwell + 200.0, "N={nodes}: turned at {turned}");
    }
}

#[test]
fn a_live_speed_message_changes_the_dwell_time_through_the_tuning_curve() {
    use s2_proto::live::{SeqGenControl, Speed};
    let (change, p) = (3000, params(16, 10, 7000));
    let slow = SeqGenControl { speed: Some(Speed::DwellSteps(70.0)), ..SeqGenControl::default() };
    let trajectory = decode(&live_run(&p, change, slow), 16, None).unwrap();
    let mean = |from: u32, to: u32| {
        let d: Vec<f64> = trajectory
            .dwells
            .iter()
            .filter(|d| d.complete && d.start >= from && d.end <= to)
            .map(|d| d.len() as f64)
            .collect();
        d.iter().sum::<f64>() / d.len() as f64
    };
    let (before, after) = (mean(1000, change), mean(change + 1500, 7000));
    assert!(after > 1.3 * before, "dwell {before:.1} → {after:.1}");
    assert!((after - 70.0).abs() < 0.05 * 70.0, "asked for 70 steps per dwell, got {after:.1}");
    // Between two whole ISIs' dwells, live too.
    let (change, p) = (2000, params(16, 10, 5000));
    let between = SeqGenControl { speed: Some(Speed::DwellSteps(13.4)), ..SeqGenControl::default() };
    let trajectory = decode(&live_run(&p, change, between), 16, None).unwrap();
    let after: Vec<f64> =
        trajectory.dwells.iter().filter(|d| d.complete && d.start >= change + 1000).map(|d| d.len() as f64).collect();
    let after = after.iter().sum::<f64>() / after.len() as f64;
    assert!((after - 13.4).abs() < 0.05 * 13.4, "asked for 13.4 steps per dwell, got {after:.2}");
}

#[test]
fn a_speed_the_design_cannot_reach_is_refused_with_the_reachable_range() {
    use s2_proto::live::{SeqGenControl, Speed};
    let p = params(16, 10, 2000);
    let mut live = LiveControl::new(&p.design, &design(&p).unwrap().job).unwrap();
    for speed in [Speed::DwellSteps(3.0), Speed::DwellSteps(500.0), Speed::Isi(2)] {
        let control = SeqGenControl { speed: Some(speed), ..SeqGenControl::default() };
        let error = live.translate(100, &control).unwrap_err().to_string();
        assert!(error.contains("reachable dwells") || error.contains("faster than"), "{error}");
    }
    let error = speed_for_dwell(&curve(16, 10, true), 500.0).unwrap_err().to_string();
    assert!(
        error.starts_with("dwell: 500 steps is outside the reachable dwells, 11.") && error.ends_with(" steps"),
        "{error}"
    );
}

#[test]
fn a_wanted_dwell_within_the_curve_is_met_within_five_per_cent_per_node() {
    for t_isi in T_ISIS {
        let p = params(16, t_isi, 6000);
        let curve = curve(16, t_isi, true);
        let (shortest, longest) = (curve[0].dwell.unwrap(), curve.last().unwrap().dwell.unwrap());
        // Per node: wanted dwells spread over the range, whole ISIs' dwells and between. At its
        // very ends a node's reach depends on its neighbours' speeds (asked for below).
        let (low, high) = (shortest + 0.05 * (longest - shortest), longest - 0.05 * (longest - shortest));
        let wanted: Vec<f64> = (0..16).map(|i| low + (high - low) * i as f64 / 15.0).collect();
        let mut run = p.clone();
        run.control.speed_isi = PerNeuron::Each(speeds_for_dwells(&p, &curve, &wanted).unwrap());
        let trajectory = decode(&simulate(&run), 16, None).unwrap();
        let warmup = warmup_steps(&p);
        for (node, &want) in wanted.iter().enumerate() {
            let lengths: Vec<f64> = trajectory
                .dwells
                .iter()
                .filter(|d| d.complete && d.node == node as u32 && d.start >= warmup)
                .map(|d| d.len() as f64)
                .collect();
            let got = lengths.iter().sum::<f64>() / lengths.len() as f64;
            assert!((got - want).abs() <= 0.05 * want, "T_ISI={t_isi} node {node}: wanted {want:.1}, got {got:.1}");
        }
        // The curve's own shortest dwell beside a node at the longest: met, or refused naming
        // what the node reaches — never silently off.
        let mut edge = vec![longest * 0.95; 16];
        edge[0] = shortest;
        if let Err(error) = speeds_for_dwells(&p, &curve, &edge) {
            assert!(error.to_string().contains("node 0: wanted"), "{error}");
        }
    }
}

#[test]
fn the_polar_decoder_follows_the_active_node() {
    let p = params(16, 10, 2000);
    let job = design(&p).unwrap().job;
    let live = LiveControl::new(&p.design, &job).unwrap();
    let mut decoder = live.decoder(&job);
    let result = simulate(&p);
    let trajectory = decode(&result, 16, None).unwrap();
    let states: Vec<_> = result.batches.iter().filter_map(|b| decoder.observe(b)).collect();
    let last = states.last().unwrap();
    assert_eq!(last.node, trajectory.dwells.last().unwrap().node);
    assert!((last.phi - std::f64::consts::TAU * last.node as f64 / 16.0).abs() < 1e-12);
    assert!(states.iter().all(|s| (0.0..=1.0).contains(&s.r)));
    assert!(states.iter().any(|s| s.r > 0.2), "the readout gives a radius");
}

#[test]
fn designs_whose_tuning_would_run_unbounded_are_refused_by_their_parameter() {
    let field = |p: &SeqGenParams| match design(p) {
        Err(SeqGenError::Parameter { field, .. }) => field,
        other => panic!("not refused by a parameter: {:?}", other.map(|d| d.job.name)),
    };
    let mut long_isi = params(5, 10, 100);
    long_isi.design.t_isi = MAX_T_ISI + 1;
    assert_eq!(field(&long_isi), "t_isi");
    let mut kicks = params(5, 10, 100);
    kicks.control.kicks = vec![(0, 0); MAX_CONTROL_EVENTS + 1];
    assert_eq!(field(&kicks), "kicks");
    let mut switches = params(5, 10, 100);
    switches.control.direction_changes = vec![(50, Direction::Descending), (10, Direction::Ascending)];
    assert_eq!(field(&switches), "switches");
}

#[test]
fn drive_isis_outside_what_a_design_takes_are_refused_by_their_parameter() {
    let field = |p: &SeqGenParams| match design(p) {
        Err(SeqGenError::Parameter { field, .. }) => field,
        other => panic!("not refused by a parameter: {:?}", other.map(|d| d.job.name)),
    };
    for radius in [0, MAX_DRIVE_ISI + 1] {
        let mut p = params(5, 10, 100);
        p.control.radius_isi = PerNeuron::Scalar(radius);
        assert_eq!(field(&p), "radius_isi", "{radius}");
    }
    for speed in [1e300, f64::INFINITY, f64::NAN, 4.0, MAX_DRIVE_ISI as f64 + 1.0] {
        let mut p = params(5, 10, 100);
        p.control.speed_isi = PerNeuron::Scalar(speed);
        assert_eq!(field(&p), "speed_isi", "{speed}");
    }
    let mut slowest = params(5, 10, 100);
    (slowest.control.speed_isi, slowest.control.radius_isi) =
        (PerNeuron::Scalar(MAX_DRIVE_ISI as f64), PerNeuron::Scalar(MAX_DRIVE_ISI));
    assert!(design(&slowest).is_ok());
}
