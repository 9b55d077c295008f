//! The arithmetic's laws, one model and one draw at a time.

use super::*;

fn lif(theta: f32, refractory: u32) -> Membrane {
    Membrane { theta, beta: 0.5, bias: 0.0, v_reset: 0.0, refractory }
}

#[test]
fn reset_by_subtraction_keeps_the_charge_above_the_threshold() {
    let m = Membrane { beta: 1.0, ..lif(1.0, 0) };
    let (mut v, mut r) = (0.0, 0);
    assert!(!membrane_step(&m, true, &mut v, &mut r, 0.75));
    assert!(membrane_step(&m, true, &mut v, &mut r, 0.75));
    assert_eq!(v, 0.5);
    // No leak: an exact hit of the threshold fires, and leaves exactly 0.
    assert!(membrane_step(&m, true, &mut v, &mut r, 0.5));
    assert_eq!(v.to_bits(), 0);
}

#[test]
fn an_adaptive_threshold_rises_at_each_spike_and_decays() {
    let m = lif(1.0, 0);
    let k = Adaptation { decay: 0.5, increment: 1.0 };
    let (mut v, mut a, mut r) = (0.0, 0.0, 0);
    assert!(adaptive_step(&m, &k, false, &mut v, &mut a, &mut r, 1.0));
    assert_eq!(a, 1.0);
    // a decays to 0.5 first: the threshold in force is 1.5.
    assert!(!adaptive_step(&m, &k, false, &mut v, &mut a, &mut r, 1.25));
    assert_eq!((v, a), (1.25, 0.5));
    assert!(adaptive_step(&m, &k, false, &mut v, &mut a, &mut r, 1.0));
    assert_eq!((v, a), (0.0, 1.25));
}

#[test]
fn an_izhikevich_neuron_spikes_at_its_peak_and_resets_to_c_and_d() {
    let k = Izhikevich { a: 0.02, b: 0.2, c: -65.0, d: 8.0, bias: 10.0 };
    let (mut v, mut u) = (-65.0f32, Izhikevich::initial_recovery(0.2f32, -65.0));
    assert_eq!(u, -13.0);
    let fired: Vec<u32> = (0..100).filter(|_| izhikevich_step(&k, &mut v, &mut u, 0.0)).collect();
    assert!(!fired.is_empty() && v < IZHIKEVICH_PEAK);
    // One half step by hand, without input: 0.04·(−65)² − 5·65 + 140 = −16, less u = −13.
    let (mut v, mut u) = (-65.0f32, -13.0f32);
    let quiet = Izhikevich { bias: 0.0, a: 0.0, ..k };
    assert!(!izhikevich_step(&quiet, &mut v, &mut u, 0.0));
    let half = -65.0f32 + 0.5 * ((0.04f32 * -65.0 * -65.0 + 5.0 * -65.0 + 140.0) - -13.0);
    assert_eq!(half, -66.5);
    let full = half + 0.5 * ((0.04f32 * half * half + 5.0 * half + 140.0) - -13.0);
    assert_eq!(v, full);
    assert_eq!(u, -13.0);
}

#[test]
fn the_normal_draw_has_mean_0_and_spread_1_within_6() {
    let draws: Vec<f64> = (0..20_000u32).map(|k| normal_draw(7, k % 100, k / 100) as f64).collect();
    let mean = draws.iter().sum::<f64>() / draws.len() as f64;
    let variance = draws.iter().map(|z| (z - mean).powi(2)).sum::<f64>() / draws.len() as f64;
    assert!(mean.abs() < 0.03 && (variance - 1.0).abs() < 0.05, "mean {mean}, variance {variance}");
    assert!(draws.iter().all(|z| z.abs() <= 6.0));
    // Within one sigma: 68.3 % for a Gaussian, 68.4 % for twelve uniforms.
    let within = draws.iter().filter(|z| z.abs() < 1.0).count() as f64 / draws.len() as f64;
    assert!((within - 0.683).abs() < 0.02, "{within}");
    assert_ne!(normal_draw(7, 0, 0), normal_draw(8, 0, 0));
    assert_ne!(normal_draw(7, 0, 0), normal_draw(7, 1, 0));
    assert_ne!(normal_draw(7, 0, 0), normal_draw(7, 0, 1));
    // A multiple of 2^-16: the sum is exact.
    let z = normal_draw(7, 3, 5);
    assert_eq!((z * 65536.0).fract(), 0.0);
}

#[test]
fn a_qubo_neuron_is_pulled_to_plus_or_minus_one_and_resets() {
    let m = Membrane { theta: 2.0, beta: 0.5, bias: 0.0, v_reset: 0.0, refractory: 0 };
    // By hand at V = 0.5, S = 1, z = 0: 0.25 − 0.1 − 0.15·0.5·(0.25 − 1) + 0.2.
    let mut v = 0.5f32;
    assert!(!qubo_step(&m, false, &mut v, 1.0, 0.0));
    assert_eq!(v, ((0.5f32 * 0.5 - 0.1 * 1.0) - (0.15f32 * 0.5) * (0.5 * 0.5 - 1.0)) + (0.1 * 2.0 + 2.0 * 0.0));
    // A draw of 1 adds theta to the noise: 0.25 + 0.05625 + 0.2 + 2 ≥ 2 spikes, and
    // subtraction keeps the charge above theta.
    let mut v = 0.5f32;
    assert!(qubo_step(&m, true, &mut v, 0.0, 1.0));
    assert_eq!(
        v,
        flush_subnormal(((0.5f32 * 0.5 - 0.0) - (0.15f32 * 0.5) * (0.25 - 1.0)) + (0.1 * 2.0 + 2.0 * 1.0) - 2.0)
    );
    let mut v = 0.5f32;
    assert!(qubo_step(&m, false, &mut v, 0.0, 1.0));
    assert_eq!(v, 0.0);
}

#[test]
fn every_model_has_one_definition_with_its_own_code_and_name() {
    for (k, model) in Model::ALL.into_iter().enumerate() {
        let definition = model.definition();
        assert_eq!(definition.code as usize, k, "{model:?}: codes follow Model::ALL");
        let json = serde_json::to_string(&model).unwrap();
        assert_eq!(json, format!("\"{}\"", definition.name));
        assert_eq!(definition.has_membrane(), model != Model::SpikeSource);
        for receptor in definition.receptors {
            let decay = Param::ALL.iter().find(|p| p.channel() == Some(*receptor)).unwrap();
            assert!(definition.params.contains(decay), "{model:?} reads the decay of its {receptor:?} channel");
        }
    }
}

#[test]
fn threshold_is_inclusive_and_resets() {
    let m = lif(1.0, 0);
    let (mut v, mut r) = (0.0, 0);
    assert!(membrane_step(&m, false, &mut v, &mut r, 1.0));
    assert_eq!(v, 0.0);
    assert!(!membrane_step(&m, false, &mut v, &mut r, 0.5));
    assert_eq!(v, 0.5);
}

#[test]
fn refractory_holds_membrane_for_exactly_the_counter() {
    let m = lif(1.0, 2);
    let (mut v, mut r) = (0.0, 0);
    assert!(membrane_step(&m, false, &mut v, &mut r, 5.0));
    assert_eq!(r, 2);
    assert!(!membrane_step(&m, false, &mut v, &mut r, 5.0));
    assert!(!membrane_step(&m, false, &mut v, &mut r, 5.0));
    assert_eq!((v, r), (0.0, 0));
    assert!(membrane_step(&m, false, &mut v, &mut r, 5.0));
}

#[test]
fn combine_matches_each_model() {
    assert_eq!(combine(Model::Lif, 3.0, 1.0, 9.0), 2.0);
    assert_eq!(combine(Model::LifGain, 3.0, 9.0, 2.0), 6.0);
    assert_eq!(combine(Model::LifGated, 3.0, 1.0, 2.0), 5.0);
}

#[test]
fn subnormal_results_flush_to_positive_zero() {
    assert_eq!(decay_and_add(0.5, f32::MIN_POSITIVE, 0).to_bits(), 0);
    assert_eq!(decay_and_add(0.5, -f32::MIN_POSITIVE, 0).to_bits(), 0);
    assert_eq!(decay_and_add(0.5, 4.0 * f32::MIN_POSITIVE, 0), 2.0 * f32::MIN_POSITIVE);
    assert_eq!(combine(Model::LifGain, f32::MIN_POSITIVE, 0.0, 0.5).to_bits(), 0);
    // x86 generates 0xffc00000 for ∞ − ∞, Arm 0x7fc00000: state keeps the latter.
    let generated = f32::INFINITY - std::hint::black_box(f32::INFINITY);
    assert_eq!(flush_subnormal(generated).to_bits(), CANONICAL_NAN_BITS);
    assert_eq!(flush_subnormal(-f32::from_bits(0x7FA0_0001)).to_bits(), CANONICAL_NAN_BITS);
}

#[test]
fn delay_ring_slots() {
    assert_eq!(arrival_slot(0, 0), 1);
    assert_eq!(arrival_slot(0, 7), 0);
    assert_eq!(arrival_slot(9, 7), current_slot(9));
}

#[test]
fn the_next_periodic_step_is_the_first_that_fires() {
    for (start, stop, isi, phase) in [(2, 15, 4, 1), (0, 20, 0, 0), (5, 6, 1, 0), (0, u32::MAX, 7, 3), (3, 40, 9, 30)] {
        for step in 0..60 {
            let first = (step..60).find(|&t| periodic_fires(t, start, stop, isi, phase)).unwrap_or(u32::MAX);
            assert_eq!(periodic_next(step, start, stop, isi, phase), first, "{start} {stop} {isi} {phase} at {step}");
        }
    }
}

#[test]
fn periodic_rule() {
    let fired: Vec<u32> = (0..20).filter(|&t| periodic_fires(t, 2, 15, 4, 1)).collect();
    assert_eq!(fired, vec![3, 7, 11]);
    assert!(!(0..20).any(|t| periodic_fires(t, 0, 20, 0, 0)));
}

#[test]
fn a_refractory_poisson_neuron_is_silent_for_its_dead_time_after_each_spike() {
    let mut ready = 0;
    let fired: Vec<u32> = (0..20).filter(|&t| poisson_fires_after(3, 0, t, 1 << 32, 4, &mut ready)).collect();
    assert_eq!(fired, [0, 5, 10, 15]);
    let (mut free, mut dead) = (0, 0);
    let (mut a, mut b) = (0u32, 0u32);
    for t in 0..100_000 {
        free += poisson_fires_after(9, 1, t, poisson_threshold(0.25), 0, &mut a) as u32;
        dead += poisson_fires_after(9, 1, t, poisson_threshold(0.25), 2, &mut b) as u32;
    }
    // p / (1 + p·T_ref): 0.25 and 1/6 per step.
    assert!((free as f64 / 1e5 - 0.25).abs() < 0.01, "{free}");
    assert!((dead as f64 / 1e5 - 1.0 / 6.0).abs() < 0.01, "{dead}");
}

/// Test vectors published in MODEL.md; a re-implementation must reproduce them.
#[test]
fn prng_test_vectors() {
    assert_eq!(mix64(0), 0);
    assert_eq!(poisson_draw(0, 0, 0), 0xA706_DD2F);
    assert_eq!(poisson_draw(42, 3, 1000), 0xBF70_60EF);
    assert_eq!(poisson_draw(7, 0, 5), 0x2EAA_3ED3);
    assert_eq!(poisson_threshold(1.0), 1 << 32);
    assert_eq!(poisson_threshold(0.5), 1 << 31);
    assert!(!poisson_fires(1, 2, 3, 0));
    assert!(poisson_fires(1, 2, 3, 1 << 32));
    // MODEL.md §6's normal draws: the sums 119065, 88650 and 35392 over 2^16.
    assert_eq!(normal_draw(0, 0, 0), 119_065.0 / 65536.0);
    assert_eq!(normal_draw(7, 3, 5), 88_650.0 / 65536.0);
    assert_eq!(normal_draw(42, 1, 1000), 35_392.0 / 65536.0);
}

#[test]
fn a_conductance_pulls_the_membrane_toward_its_reversal_potential_and_no_further() {
    let k = Conductance { e_exc: 4.0, e_inh: -1.0, g_unit_exc: 0.125, g_unit_inh: 0.25 };
    // At rest, 2 units of excitation close a quarter of the way to e_exc; inhibition pulls down.
    assert_eq!(conductance_drive(&k, 0.0, 2.0, 0.0), 1.0);
    assert_eq!(conductance_drive(&k, 0.0, 0.0, 2.0), -0.5);
    // At a reversal potential its own channel adds nothing, and past it the drive turns back.
    assert_eq!(conductance_drive(&k, 4.0, 8.0, 0.0), 0.0);
    assert_eq!(conductance_drive(&k, 5.0, 8.0, 0.0), -1.0);
    assert_eq!(conductance_drive(&k, -1.0, 0.0, 8.0), 0.0);
    // The same excitation moves a depolarised membrane less: the driving force is smaller.
    assert!(conductance_drive(&k, 2.0, 2.0, 0.0) < conductance_drive(&k, 0.0, 2.0, 0.0));
    // With the membrane step, V approaches e_exc under a held conductance and never passes it.
    let m = Membrane { theta: 10.0, beta: 1.0, bias: 0.0, v_reset: 0.0, refractory: 0 };
    let (mut v, mut r) = (0.0f32, 0);
    for _ in 0..200 {
        let drive = conductance_drive(&k, v, 4.0, 0.0);
        assert!(!membrane_step(&m, false, &mut v, &mut r, drive));
        assert!(v <= 4.0);
    }
    assert!(v > 3.99, "{v}");
}

#[test]
fn the_sine_of_turns_is_within_its_bound_everywhere_and_exact_at_its_vectors() {
    // MODEL.md §6b's test vectors.
    assert_eq!(sine_turns(0).to_bits(), 0);
    assert_eq!(sine_turns(1 << 30), 1.0);
    assert_eq!(sine_turns(1 << 31).to_bits(), 0x8000_0000);
    assert_eq!(sine_turns(3 << 30), -1.0);
    assert_eq!(sine_turns(0x1555_5555).to_bits(), 0x3F00_0000, "a twelfth of a turn: sin 30° = 0.5");
    // Odd symmetry and the bound over a sweep of every quarter.
    let mut worst = 0.0f64;
    for k in 0..200_000u32 {
        let turns = k.wrapping_mul(21_474_836).wrapping_add(k >> 3);
        let exact = (turns as f64 / 4_294_967_296.0 * std::f64::consts::TAU).sin();
        worst = worst.max((sine_turns(turns) as f64 - exact).abs());
        assert_eq!(sine_turns(turns.wrapping_neg()).abs().to_bits(), sine_turns(turns).abs().to_bits());
    }
    assert!(worst < 1.7e-7, "{worst}");
}

#[test]
fn a_current_has_its_value_only_within_its_range() {
    use crate::{CurrentChange, CurrentSource, NoiseCurrent, SineCurrent};
    let steps = CurrentSource::Steps(vec![
        CurrentChange { step: 2, amplitude: 0.5 },
        CurrentChange { step: 5, amplitude: -0.25 },
        CurrentChange { step: 7, amplitude: 0.0 },
    ]);
    let values: Vec<f32> = (0..9).map(|t| current_value(&steps, 0, t)).collect();
    assert_eq!(values, [0.0, 0.0, 0.5, 0.5, 0.5, -0.25, -0.25, 0.0, 0.0]);
    // A quarter turn per step from phase 0: 0, 1, 0, −1, off at 6.
    let sine = CurrentSource::Sine(SineCurrent {
        amplitude: 2.0,
        offset: 1.0,
        frequency: 1 << 30,
        phase: 0,
        start: 2,
        stop: Some(6),
    });
    let values: Vec<f32> = (0..7).map(|t| current_value(&sine, 3, t)).collect();
    assert_eq!(values, [0.0, 0.0, 1.0, 3.0, 1.0, -1.0, 0.0]);
    // A new draw every 3 steps from the start, each neuron its own.
    let noise =
        CurrentSource::Noise(NoiseCurrent { mean: 0.5, stdev: 0.25, seed: 9, interval: 3, start: 4, stop: None });
    assert_eq!(current_value(&noise, 1, 3), 0.0);
    for t in 4..13 {
        let expected = 0.5 + 0.25 * normal_draw(9, 1, (t - 4) / 3);
        assert_eq!(current_value(&noise, 1, t).to_bits(), expected.to_bits(), "step {t}");
    }
    assert_ne!(current_value(&noise, 1, 4), current_value(&noise, 2, 4));
    assert_eq!(biased(0.25, add_current(add_current(0.0, 0.5), -0.75)), 0.0);
}
