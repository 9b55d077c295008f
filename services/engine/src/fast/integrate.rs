//! One step of a population's neurons: the common state, the class lists, and the loops of
//! the models the classes do not stand for.

use super::*;

/// MODEL.md's steps 1–6 for the common state, whose only input is the population-wide part.
pub(super) fn step_common(
    model: Model,
    subtract: bool,
    (membrane, alpha, _): &(Membrane, [f32; 3], f32),
    common: &mut Common,
    broadcast: [i32; 3],
) {
    for receptor in model.receptors() {
        let c = receptor.index();
        common.traces[c] = model::decay_and_add(alpha[c], common.traces[c], broadcast[c]);
    }
    let [exc, inh, gain] = common.traces;
    common.spiked = model::membrane_step(
        membrane,
        subtract,
        &mut common.v,
        &mut common.left,
        model::combine(model, exc, inh, gain),
    );
}

/// A block's spike flags where every neuron or none spiked.
pub(super) fn all_or_none(spiked: bool) -> u8 {
    if spiked {
        u8::MAX
    } else {
        0
    }
}

/// The block the common state stands for, written out.
pub(super) fn materialize(common: &Common) -> Block {
    Block {
        v: F8::splat(common.v),
        left: C8([common.left; WIDTH]),
        traces: common.traces.map(F8::splat),
        spiked: all_or_none(common.spiked),
    }
}

/// Each channel's population-wide input of `step` (0 for the channels the model lacks), taken.
#[inline(always)]
pub(super) fn broadcast_now(rings: &mut [Option<Ring>; 3], step: u32) -> [i32; 3] {
    rings.each_mut().map(|ring| ring.as_mut().map_or(0, |ring| std::mem::take(&mut ring.broadcast[ring.current(step)])))
}

/// Each channel's ring slot of `step` (empty for the channels the model lacks).
#[inline(always)]
pub(super) fn rows_now(rings: &mut [Option<Ring>; 3], blocks: usize, step: u32) -> [&mut [I8]; 3] {
    rings.each_mut().map(|ring| match ring {
        Some(ring) => {
            let slot = ring.current(step);
            &mut ring.pending[slot * blocks..(slot + 1) * blocks]
        }
        None => &mut [],
    })
}

/// MODEL.md's membrane update of a neuron with bias ±0, drive +0 and no refractory hold:
/// `flush((beta·V + 0) + B)` is `flush(beta·V)` (adding a zero changes no nonzero value, and
/// flush makes every zero +0). With `beta` in [0, 1] and theta > 0, a V below theta stays below
/// it (a positive V never grows, the rounded product of a factor ≤ 1; a negative one stays ≤ 0;
/// −∞ and NaN never reach theta), so no neuron of such a block spikes, whatever its reset.
#[inline(always)]
pub(super) fn decay_membrane<L: Lanes>(beta: L, v: L) -> L {
    model::flush_subnormal(beta.mul(v))
}

/// `v` after `steps` decays.
#[inline(always)]
pub(super) fn decayed<L: Lanes>(beta: L, v: L, steps: u32) -> L {
    (0..steps).fold(v, |v, _| decay_membrane(beta, v))
}

/// A decaying block's state after step `to`, from that after step `from` (≤ `to`): each step's
/// decay, and the gain trace's population-wide input (see [`Class::Decaying`]). A gain trace
/// that follows the common state is `gain_then`, the common state's after `to`.
#[inline(always)]
pub(super) fn catch_up<const GAIN: bool>(
    block: &mut Block,
    (membrane, alpha): (&Membrane<F8>, &[F8; 3]),
    (follows, gain_then): (u8, F8),
    gain_input: &[i32; DECAY_EVERY],
    (from, to): (u32, u32),
) {
    block.v = decayed(membrane.beta, block.v, to - from);
    if GAIN && follows & 4 != 0 {
        block.traces[2] = gain_then;
    } else if GAIN {
        for s in from + 1..=to {
            let input = I8([gain_input[s as usize % DECAY_EVERY]; WIDTH]);
            block.traces[2] = model::decay_and_add(alpha[2], block.traces[2], input);
        }
    }
}

/// Which of a block's traces equal the common state's in every lane (bit c for channel c).
#[inline(always)]
pub(super) fn following<const EXC: bool, const INH: bool, const GAIN: bool>(
    block: &Block,
    common: Option<&Common>,
) -> u8 {
    let Some(c) = common else { return 0 };
    let equal = |on: bool, channel: usize| on && block.traces[channel].all_bits(c.traces[channel]);
    equal(EXC, 0) as u8 | (equal(INH, 1) as u8) << 1 | (equal(GAIN, 2) as u8) << 2
}

/// Whether a block equals the common state `c` bit for bit, spike flags included.
#[inline(always)]
pub(super) fn equals_common<const EXC: bool, const INH: bool, const GAIN: bool>(block: &Block, c: &Common) -> bool {
    (!GAIN || block.traces[2].all_bits(c.traces[2]))
        && block.v.all_bits(c.v)
        && (!EXC || block.traces[0].all_bits(c.traces[0]))
        && (!INH || block.traces[1].all_bits(c.traces[1]))
        && block.left.all(c.left)
        && block.spiked == all_or_none(c.spiked)
}

/// The class of a block after its update.
#[inline(always)]
pub(super) fn classify<const EXC: bool, const INH: bool, const GAIN: bool>(
    block: &Block,
    membrane: &Membrane<F8>,
    can_rest: bool,
    common: Option<&Common>,
) -> Class {
    if common.is_some_and(|c| equals_common::<EXC, INH, GAIN>(block, c)) {
        return Class::Common;
    }
    let exc = if EXC { block.traces[0].bits_or() } else { 0 };
    let inh = if INH { block.traces[1].bits_or() } else { 0 };
    match exc | inh | block.left.or() {
        0 if can_rest && block.v.bits_or() == 0 && block.spiked == 0 => Class::Rest,
        0 if can_rest && block.spiked == 0 && !block.v.ge(membrane.theta).any() => Class::Decaying,
        0 => Class::Quiet,
        _ => Class::Active,
    }
}

/// One step of a neuron population: first the blocks with input of their own, then each class's
/// list, each block doing only what its class needs (see [`Class`]). Returns whether any neuron
/// spiked.
#[inline(always)]
pub(super) fn integrate<
    const EXC: bool,
    const INH: bool,
    const GAIN: bool,
    const UNIFORM: bool,
    const SUBTRACTS: bool,
>(
    model: Model,
    params: &NeuronParams,
    state: &mut NeuronState,
    step: u32,
) -> bool {
    if !state.tracked {
        return integrate_every_block::<EXC, INH, GAIN, UNIFORM, SUBTRACTS>(model, params, state, step);
    }
    let n = state.blocks.len();
    let NeuronState {
        blocks,
        class,
        listed,
        rings,
        due,
        due_bits,
        visited,
        decayed_to,
        gain_input,
        follows,
        moves,
        fired,
        common,
        ..
    } = state;
    let broadcast = broadcast_now(rings, step);
    gain_input[step as usize % DECAY_EVERY] = broadcast[2];
    let previous = *common;
    if let (Some(c), Some(one)) = (common.as_mut(), &params.common) {
        step_common(model, SUBTRACTS, one, c, broadcast);
    }
    let common = *common;
    let common_traces = common.map_or([F8::splat(0.0); 3], |c| c.traces.map(F8::splat));
    // Uniform parameters are found once; the per-block arrays cut to n entries share one bounds
    // test per block.
    let uniform = (&params.membrane[0], &params.alpha[0]);
    let parameters = |b: usize| if UNIFORM { uniform } else { (&params.membrane[b], &params.alpha[b]) };
    let (blocks, visited, follows, decayed_to) =
        (&mut blocks[..n], &mut visited[..n], &mut follows[..n], &mut decayed_to[..n]);
    // A decaying block about to take this step whole is first brought up to the last one.
    let gain_before = F8::splat(previous.map_or(0.0, |c| c.traces[2]));
    let gain_input = &*gain_input;
    let bring_up = |block: &mut Block, parameters, follows: u8, from: u32| {
        catch_up::<GAIN>(block, parameters, (follows, gain_before), gain_input, (from, step - 1));
    };
    fired.clear();
    moves.clear();

    // Blocks with input of their own this step: the whole step (written out first if the
    // common state stood for them).
    let slot = model::current_slot(step);
    // Only these read their rows of the ring (the lists' blocks have no input of their own).
    if !due[slot].is_empty() {
        let mut rows = rows_now(rings, n, step);
        for &b in &due[slot] {
            let b = b as usize;
            due_bits[b] &= !(1 << slot);
            visited[b] = step;
            if class[b] == Class::Common {
                blocks[b] = materialize(previous.as_ref().expect("common blocks have a common state"));
            }
            let (membrane, alpha) = parameters(b);
            if class[b] == Class::Decaying {
                bring_up(&mut blocks[b], (membrane, alpha), follows[b], decayed_to[b]);
            }
            let spiked = update_block::<EXC, INH, GAIN, true, SUBTRACTS>(
                model,
                membrane,
                alpha,
                &mut blocks[b],
                take_all::<EXC, INH, GAIN>(&mut rows, b, &broadcast),
                (0, &common_traces),
                F8::splat_mask(SUBTRACTS),
            );
            if spiked != 0 {
                fired.push(b as u32);
            }
            let now = classify::<EXC, INH, GAIN>(&blocks[b], membrane, params.can_rest[b], common.as_ref());
            follows[b] = following::<EXC, INH, GAIN>(&blocks[b], common.as_ref());
            moves.push((b as u32, now));
        }
        due[slot].clear();
    }

    // Fan-out marks every block with input of its own, on any channel, so the blocks left have
    // only the population-wide input. Population-wide excitatory or inhibitory input moves every
    // trace but the common state's.
    let shared = broadcast.map(|x| I8([x; WIDTH]));
    let stirred = (EXC && broadcast[0] != 0) || (INH && broadcast[1] != 0);
    let rest_is_common = common.is_some_and(|c| c.at_rest());
    // Each list in a loop of its own, so that no block asks what its list is. Of the decaying
    // lists only this step's is visited, but for population-wide stirring.
    const EVERY_LIST: [usize; LISTS] = [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10];
    let unstirred = [0, 1, 2, Class::Decaying.list(step as usize)];
    for &index in if stirred { &EVERY_LIST[..] } else { &unstirred[..] } {
        let list = &listed[index];
        if list.is_empty() {
            continue;
        }
        let path = Class::of_list(index);
        match path {
            Class::Rest if !stirred => {
                for &b in list {
                    let b = b as usize;
                    if visited[b] == step {
                        continue;
                    }
                    let alpha = parameters(b).1;
                    let block = &mut blocks[b];
                    if GAIN {
                        block.traces[2] =
                            trace(alpha[2], block.traces[2], shared[2], follows[b] & 4 != 0, common_traces[2]);
                    }
                    if rest_is_common && (!GAIN || common.is_some_and(|c| block.traces[2].all_bits(c.traces[2]))) {
                        moves.push((b as u32, Class::Common));
                    }
                }
            }
            Class::Decaying if !stirred => {
                for &b in list {
                    let b = b as usize;
                    if visited[b] == step {
                        continue;
                    }
                    let block = &mut blocks[b];
                    let gain = (follows[b], common_traces[2]);
                    catch_up::<GAIN>(block, parameters(b), gain, gain_input, (decayed_to[b], step));
                    decayed_to[b] = step;
                    if block.v.bits_or() == 0 {
                        moves.push((b as u32, Class::Rest));
                    }
                }
            }
            _ => {
                let quiet = path == Class::Quiet && !stirred;
                // A population resets alike in every lane.
                let all = F8::splat_mask(SUBTRACTS);
                for &b in list {
                    let b = b as usize;
                    if visited[b] == step {
                        continue;
                    }
                    let (membrane, alpha) = parameters(b);
                    let block = &mut blocks[b];
                    if path == Class::Decaying {
                        bring_up(block, (membrane, alpha), follows[b], decayed_to[b]);
                    }
                    let followed = (follows[b], &common_traces);
                    let spiked = if quiet {
                        update_block::<EXC, INH, GAIN, false, SUBTRACTS>(
                            model, membrane, alpha, block, shared, followed, all,
                        )
                    } else {
                        update_block::<EXC, INH, GAIN, true, SUBTRACTS>(
                            model, membrane, alpha, block, shared, followed, all,
                        )
                    };
                    if spiked != 0 {
                        fired.push(b as u32);
                    }
                    // An active block is right whatever its state, so it is classed again only
                    // every few steps; any other block on this path was stirred and must be.
                    if path == Class::Active && !(step as usize + b).is_multiple_of(RECLASS_ACTIVE_EVERY) {
                        continue;
                    }
                    let now = classify::<EXC, INH, GAIN>(block, membrane, params.can_rest[b], common.as_ref());
                    follows[b] = following::<EXC, INH, GAIN>(block, common.as_ref());
                    // A decaying block stays in its list, but its state is now this step's.
                    if now != path || now == Class::Decaying {
                        moves.push((b as u32, now));
                    }
                }
            }
        }
    }
    let mut any = !fired.is_empty();
    for k in 0..state.moves.len() {
        let (b, to) = state.moves[k];
        state.reclassify(b, to);
        if to == Class::Decaying {
            state.decayed_to[b as usize] = step;
        }
    }
    // The spike flags of blocks the common state stands for follow its spikes.
    if let (Some(now), Some(was)) = (common, previous) {
        if now.spiked || was.spiked {
            let flags = all_or_none(now.spiked);
            for (block, _) in state.blocks.iter_mut().zip(&state.class).filter(|(_, &c)| c == Class::Common) {
                block.spiked = flags;
            }
            any |= now.spiked;
        }
    }
    any
}

/// One step of an untracked population: every block, the whole step.
#[inline(always)]
pub(super) fn integrate_every_block<
    const EXC: bool,
    const INH: bool,
    const GAIN: bool,
    const UNIFORM: bool,
    const SUBTRACTS: bool,
>(
    model: Model,
    params: &NeuronParams,
    state: &mut NeuronState,
    step: u32,
) -> bool {
    let n = state.blocks.len();
    let NeuronState { blocks, rings, fired, .. } = state;
    let broadcast = broadcast_now(rings, step);
    let mut rows = rows_now(rings, n, step);
    fired.clear();
    for (b, block) in blocks.iter_mut().enumerate() {
        let j = if UNIFORM { 0 } else { b };
        let input = take_all::<EXC, INH, GAIN>(&mut rows, b, &broadcast);
        let no_common = (0, &[F8::splat(0.0); 3]);
        let (membrane, alpha) = (&params.membrane[j], &params.alpha[j]);
        let all = F8::splat_mask(SUBTRACTS);
        if update_block::<EXC, INH, GAIN, true, SUBTRACTS>(model, membrane, alpha, block, input, no_common, all) != 0 {
            fired.push(b as u32);
        }
    }
    !fired.is_empty()
}

/// What a model's steps 4–6 do to one block, given its parameter index, its index, the block,
/// its second variable and its drive: which lanes spiked.
pub(super) trait BlockUpdate: Fn(usize, usize, &mut Block, &mut F8, F8) -> M8 {}
impl<F: Fn(usize, usize, &mut Block, &mut F8, F8) -> M8> BlockUpdate for F {}

/// One step of a population of a model the classes do not stand for (`alif`, `izhikevich`,
/// `lif_prob`, `qubo_neuron`, `lif_cond`): every block, the whole step, `update` doing steps 4–6
/// of its model.
#[inline(always)]
pub(super) fn integrate_second<const UNIFORM: bool>(
    params: &NeuronParams,
    state: &mut NeuronState,
    step: u32,
    update: impl BlockUpdate,
) -> bool {
    let n = state.blocks.len();
    let NeuronState { blocks, rings, fired, second, .. } = state;
    let broadcast = broadcast_now(rings, step);
    let mut rows = rows_now(rings, n, step);
    fired.clear();
    for (b, (block, second)) in blocks.iter_mut().zip(second.iter_mut()).enumerate() {
        let j = if UNIFORM { 0 } else { b };
        let input = take_all::<true, true, false>(&mut rows, b, &broadcast);
        let drive =
            drive::<true, true, false, true>(params.model, &params.alpha[j], block, input, (0, &[F8::splat(0.0); 3]));
        block.spiked = update(j, b, block, second, drive).bits();
        if block.spiked != 0 {
            fired.push(b as u32);
        }
    }
    !fired.is_empty()
}

/// `alif`'s steps 4–6 for a block.
#[inline(always)]
pub(super) fn adaptive(params: &NeuronParams) -> impl BlockUpdate + '_ {
    let subtract = F8::splat_mask(params.subtracts);
    move |j, _, block, a, drive| {
        let (membrane, adaptation) = (&params.membrane[j], &params.adaptation[j]);
        model::adaptive_step(membrane, adaptation, subtract, &mut block.v, a, &mut block.left, drive)
    }
}

/// `izhikevich`'s steps 4–6 for a block.
#[inline(always)]
pub(super) fn izhikevich(params: &NeuronParams) -> impl BlockUpdate + '_ {
    move |j, _, block, u, drive| model::izhikevich_step(&params.izhikevich[j], &mut block.v, u, drive)
}

/// `lif_prob`'s steps 4–6 for a block at `step`: a neuron at or above its threshold spikes by
/// its draw. Padding neurons draw for indices past the population; their spikes are dropped.
#[inline(always)]
pub(super) fn probabilistic(params: &NeuronParams, step: u32) -> impl BlockUpdate + '_ {
    let subtract = F8::splat_mask(params.subtracts);
    let (seed, thresholds) = (params.chance.0, &params.chance.1);
    move |j, b, block, _, drive| {
        let fires = |lane: usize| {
            let i = b * WIDTH + lane;
            thresholds.get(i).is_some_and(|&t| model::poisson_fires(seed, i as u32, step, t))
        };
        model::probabilistic_step(&params.membrane[j], subtract, &mut block.v, &mut block.left, drive, fires)
    }
}

/// `qubo_neuron`'s steps 4–6 for a block at `step`, each lane with its normal draw (padding
/// lanes draw for indices past the population; their spikes are dropped).
#[inline(always)]
pub(super) fn qubo(params: &NeuronParams, step: u32) -> impl BlockUpdate + '_ {
    let subtract = F8::splat_mask(params.subtracts);
    let seed = params.chance.0;
    move |j, b, block, _, drive| {
        let z = F8::from_each(|lane| model::normal_draw(seed, (b * WIDTH + lane) as u32, step));
        model::qubo_step(&params.membrane[j], subtract, &mut block.v, drive, z)
    }
}

/// `lif_cond`'s steps 3–6 for a block: its drive from the membrane and the traces (the
/// traces' step 2 is done; the drive of [`model::combine`] is +0 for it), then `lif`'s.
#[inline(always)]
pub(super) fn conducting(params: &NeuronParams) -> impl BlockUpdate + '_ {
    let subtract = F8::splat_mask(params.subtracts);
    move |j, _, block, _, _| {
        let [exc, inh, _] = block.traces;
        let drive = model::conductance_drive(&params.conductance[j], block.v, exc, inh);
        model::membrane_step(&params.membrane[j], subtract, &mut block.v, &mut block.left, drive)
    }
}

/// One step of a `lif_alpha` population: every block, each channel's current and rise (step 2),
/// its drive from both, then `lif`'s steps 4–6.
#[inline(always)]
pub(super) fn integrate_alpha<const UNIFORM: bool>(params: &NeuronParams, state: &mut NeuronState, step: u32) -> bool {
    let n = state.blocks.len();
    let NeuronState { blocks, rings, fired, rise, .. } = state;
    let broadcast = broadcast_now(rings, step);
    let mut rows = rows_now(rings, n, step);
    let subtract = F8::splat_mask(params.subtracts);
    fired.clear();
    for (b, (block, rise)) in blocks.iter_mut().zip(rise.iter_mut()).enumerate() {
        let j = if UNIFORM { 0 } else { b };
        let [exc_input, inh_input, _] = take_all::<true, true, false>(&mut rows, b, &broadcast);
        let (alpha, [mut exc, mut inh, gain]) = (&params.alpha[j], block.traces);
        let [rise_exc, rise_inh] = rise;
        model::alpha_channel(alpha[0], &mut exc, rise_exc, exc_input);
        model::alpha_channel(alpha[1], &mut inh, rise_inh, inh_input);
        block.traces = [exc, inh, gain];
        let drive = model::alpha_drive(&params.alpha_shape[j], [exc, inh], *rise);
        block.spiked = model::membrane_step(&params.membrane[j], subtract, &mut block.v, &mut block.left, drive).bits();
        if block.spiked != 0 {
            fired.push(b as u32);
        }
    }
    !fired.is_empty()
}

/// Dispatch on the model so that each gets its own loop, and on the reset: a population that
/// does not subtract never computes `V − θ`.
#[inline(always)]
pub(super) fn integrate_model(params: &NeuronParams, state: &mut NeuronState, step: u32) -> bool {
    match (params.model, params.uniform, params.subtracts) {
        (Model::Alif, false, _) => integrate_second::<false>(params, state, step, adaptive(params)),
        (Model::Alif, true, _) => integrate_second::<true>(params, state, step, adaptive(params)),
        (Model::Izhikevich, false, _) => integrate_second::<false>(params, state, step, izhikevich(params)),
        (Model::Izhikevich, true, _) => integrate_second::<true>(params, state, step, izhikevich(params)),
        (Model::LifProb, false, _) => integrate_second::<false>(params, state, step, probabilistic(params, step)),
        (Model::LifProb, true, _) => integrate_second::<true>(params, state, step, probabilistic(params, step)),
        (Model::QuboNeuron, false, _) => integrate_second::<false>(params, state, step, qubo(params, step)),
        (Model::QuboNeuron, true, _) => integrate_second::<true>(params, state, step, qubo(params, step)),
        (Model::LifCond, false, _) => integrate_second::<false>(params, state, step, conducting(params)),
        (Model::LifCond, true, _) => integrate_second::<true>(params, state, step, conducting(params)),
        (Model::LifAlpha, false, _) => integrate_alpha::<false>(params, state, step),
        (Model::LifAlpha, true, _) => integrate_alpha::<true>(params, state, step),
        (Model::SpikeSource, _, _) => unreachable!("sources have no membrane"),
        (_, _, true) => integrate_membrane::<true>(params, state, step),
        (_, _, false) => integrate_membrane::<false>(params, state, step),
    }
}

#[inline(always)]
pub(super) fn integrate_membrane<const SUBTRACTS: bool>(
    params: &NeuronParams,
    state: &mut NeuronState,
    step: u32,
) -> bool {
    use Model::{Lif, LifGain, LifGated};
    match (params.model, params.uniform) {
        (Lif, false) => integrate::<true, true, false, false, SUBTRACTS>(Lif, params, state, step),
        (Lif, true) => integrate::<true, true, false, true, SUBTRACTS>(Lif, params, state, step),
        (LifGain, false) => integrate::<true, false, true, false, SUBTRACTS>(LifGain, params, state, step),
        (LifGain, true) => integrate::<true, false, true, true, SUBTRACTS>(LifGain, params, state, step),
        (LifGated, false) => integrate::<true, true, true, false, SUBTRACTS>(LifGated, params, state, step),
        (LifGated, true) => integrate::<true, true, true, true, SUBTRACTS>(LifGated, params, state, step),
        (
            Model::Alif
            | Model::Izhikevich
            | Model::LifProb
            | Model::QuboNeuron
            | Model::LifCond
            | Model::LifAlpha
            | Model::SpikeSource,
            _,
        ) => {
            unreachable!("integrate_model sends these elsewhere")
        }
    }
}

/// Append `base + i` for every neuron `i < size` that spiked, in order (padding neurons of a
/// uniform population may spike; they are not part of the network).
pub(super) fn collect_spikes(state: &mut NeuronState, size: usize, base: u32, out: &mut Vec<u32>) {
    let mut emit = |b: usize, flags: u8| {
        let first = b * WIDTH;
        let mut left = if first + WIDTH <= size { flags } else { flags & ((1u8 << (size - first)) - 1) };
        while left != 0 {
            out.push(base + (first + left.trailing_zeros() as usize) as u32);
            left &= left - 1;
        }
    };
    if state.common.is_some_and(|c| c.spiked) {
        for (b, block) in state.blocks.iter().enumerate() {
            emit(b, block.spiked);
        }
    } else {
        state.fired.sort_unstable();
        for &b in &state.fired {
            emit(b as usize, state.blocks[b as usize].spiked);
        }
    }
}
