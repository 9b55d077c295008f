//! Injected currents (MODEL.md §6b): each source's value at a step, exact in integer and
//! binary32 arithmetic, and how the values of a step reach a neuron's bias.

use super::{flush_subnormal, normal_draw};
use crate::{CurrentChange, CurrentSource};

/// The coefficients of `sin(π/2 · y) ≈ y·(C1 + z·(C3 + z·(C5 + z·(C7 + z·C9))))`, `z = y²`, on
/// `[0, 1]`: a least-maximum-error fit rounded to binary32, `C3` then one unit in the last place
/// nearer 0 so that the peak is exactly 1 (within 1.7·10⁻⁷ of the sine there).
const SINE: [f32; 5] = [
    f32::from_bits(0x3FC9_0FDA),
    f32::from_bits(0xBF25_5DDB),
    f32::from_bits(0x3DA3_33D4),
    f32::from_bits(0xBB99_1C17),
    f32::from_bits(0x391E_4C4E),
];

/// `sin(2π · turns / 2³²)` by MODEL.md §6b: the quarter turn by the top two bits, the
/// fraction of the quarter (mirrored in the odd quarters) exactly in integers, then one
/// polynomial in binary32, every operation rounded once.
pub fn sine_turns(turns: u32) -> f32 {
    let quarter = turns >> 30;
    let within = turns & 0x3FFF_FFFF;
    let from_peak = if quarter & 1 == 1 { 0x4000_0000 - within } else { within };
    let y = from_peak as f32 * (1.0 / 1_073_741_824.0);
    let z = y * y;
    let [c1, c3, c5, c7, c9] = SINE;
    let s = y * (c1 + z * (c3 + z * (c5 + z * (c7 + z * c9))));
    if quarter >= 2 {
        -s
    } else {
        s
    }
}

/// The amplitude in force at `step` of piecewise-constant `changes` (strictly increasing
/// steps): the last change at or before it, +0 before the first.
pub fn amplitude_at(changes: &[CurrentChange], step: u32) -> f32 {
    let after = changes.partition_point(|c| c.step <= step);
    if after == 0 {
        0.0
    } else {
        changes[after - 1].amplitude
    }
}

/// Whether `step` is in `[start, stop)` (no `stop`: the end of the run).
fn within(step: u32, start: u32, stop: Option<u32>) -> bool {
    step >= start && stop.is_none_or(|stop| step < stop)
}

/// The value of `source` at `step` for neuron `neuron` (its index in its population).
pub fn current_value(source: &CurrentSource, neuron: u32, step: u32) -> f32 {
    match source {
        CurrentSource::Steps(changes) => amplitude_at(changes, step),
        CurrentSource::Sine(s) if within(step, s.start, s.stop) => {
            let turns = s.phase.wrapping_add(s.frequency.wrapping_mul(step - s.start));
            flush_subnormal(s.offset + s.amplitude * sine_turns(turns))
        }
        CurrentSource::Noise(n) if within(step, n.start, n.stop) => {
            let draw = normal_draw(n.seed, neuron, (step - n.start) / n.interval);
            flush_subnormal(n.mean + n.stdev * draw)
        }
        CurrentSource::Sine(_) | CurrentSource::Noise(_) => 0.0,
    }
}

/// The sum of a neuron's injected currents so far this step with one more value.
#[inline(always)]
pub fn add_current(sum: f32, value: f32) -> f32 {
    flush_subnormal(sum + value)
}

/// The bias in force at a step of a neuron of a population with injected currents, given the
/// sum of its currents then.
#[inline(always)]
pub fn biased(bias: f32, injected: f32) -> f32 {
    flush_subnormal(bias + injected)
}
