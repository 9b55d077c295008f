//! An image's bytes: each region written as `LAYOUT.md` lays it out, the layout of the whole,
//! and an image read back from SRAM (`encode`, `decode`, `layout`, `patch_run`).

use super::*;

pub(super) struct Writer(Vec<u8>);

impl Writer {
    pub(super) fn u8(&mut self, v: u8) {
        self.0.push(v);
    }
    pub(super) fn u16(&mut self, v: u16) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    pub(super) fn u32(&mut self, v: u32) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    pub(super) fn i32(&mut self, v: i32) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    pub(super) fn u64(&mut self, v: u64) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    pub(super) fn f32(&mut self, v: f32) {
        self.u32(v.to_bits());
    }
    pub(super) fn values<T: Copy>(&mut self, values: &Values<T>, put: impl Fn(&mut Self, T)) {
        match values {
            Values::Uniform(v) => {
                self.u8(1);
                self.u32(1);
                put(self, *v);
            }
            Values::Each(list) => {
                self.u8(0);
                self.u32(list.len() as u32);
                list.iter().for_each(|&v| put(self, v));
            }
        }
    }
}

pub(super) struct Reader<'a> {
    pub(super) bytes: &'a [u8],
    pub(super) at: usize,
    pub(super) region: &'static str,
}

impl<'a> Reader<'a> {
    pub(super) fn take(&mut self, n: usize) -> Result<&'a [u8], ImageError> {
        let slice = self
            .bytes
            .get(self.at..self.at + n)
            .ok_or(ImageError::Truncated { region: self.region, offset: self.at })?;
        self.at += n;
        Ok(slice)
    }
    pub(super) fn u8(&mut self) -> Result<u8, ImageError> {
        Ok(self.take(1)?[0])
    }
    pub(super) fn u16(&mut self) -> Result<u16, ImageError> {
        Ok(u16::from_le_bytes(self.take(2)?.try_into().unwrap()))
    }
    pub(super) fn u32(&mut self) -> Result<u32, ImageError> {
        Ok(u32::from_le_bytes(self.take(4)?.try_into().unwrap()))
    }
    pub(super) fn i32(&mut self) -> Result<i32, ImageError> {
        Ok(i32::from_le_bytes(self.take(4)?.try_into().unwrap()))
    }
    pub(super) fn u64(&mut self) -> Result<u64, ImageError> {
        Ok(u64::from_le_bytes(self.take(8)?.try_into().unwrap()))
    }
    pub(super) fn f32(&mut self) -> Result<f32, ImageError> {
        Ok(f32::from_bits(self.u32()?))
    }
    pub(super) fn values<T>(
        &mut self,
        get: impl Fn(&mut Self) -> Result<T, ImageError>,
    ) -> Result<Values<T>, ImageError> {
        let uniform = self.u8()? == 1;
        let count = self.u32()? as usize;
        if uniform {
            return Ok(Values::Uniform(get(self)?));
        }
        // Each entry is at least one byte: a count larger than what is left is a truncation.
        if count > self.bytes.len().saturating_sub(self.at) {
            return Err(ImageError::Truncated { region: self.region, offset: self.at });
        }
        Ok(Values::Each((0..count).map(|_| get(self)).collect::<Result<_, _>>()?))
    }
}

/// An int21 synapse in one word (LAYOUT.md): target in bits 0–7, delay in 8–10, weight in 11–31.
pub(super) fn wide_synapse(target: u8, weight: i32, delay: u8) -> u32 {
    target as u32 | (delay as u32 & 7) << 8 | (weight as u32) << 11
}

pub(super) fn of_wide_synapse(word: u32) -> (u8, i32, u8) {
    (word as u8, (word as i32) >> 11, (word >> 8 & 7) as u8)
}

pub(super) fn model_of(code: u8) -> Result<Model, ImageError> {
    Model::ALL.into_iter().find(|m| m.definition().code == code).ok_or(ImageError::BadCode { what: "model", code })
}

pub(super) fn put_neuron(w: &mut Writer, model: Model, r: NeuronRecord) {
    for v in [r.theta, r.beta, r.bias, r.v_reset, r.v_init] {
        w.f32(v);
    }
    w.u32(r.refractory);
    r.alpha.iter().for_each(|&a| w.f32(a));
    w.u32(r.subtract as u32);
    match model {
        Model::Alif => r.adaptation.iter().for_each(|&a| w.f32(a)),
        Model::Izhikevich => r.izhikevich.iter().for_each(|&k| w.f32(k)),
        Model::LifProb => {
            w.u64(r.chance.0);
            w.u32(r.chance.1);
            w.u64(r.chance.2);
        }
        Model::QuboNeuron => {
            w.u64(r.chance.0);
            w.u32(r.chance.1);
        }
        Model::LifCond => r.conductance.iter().for_each(|&k| w.f32(k)),
        Model::LifAlpha => r.rise.iter().for_each(|&k| w.f32(k)),
        Model::Lif | Model::LifGain | Model::LifGated | Model::SpikeSource => {}
    }
}

pub(super) fn get_neuron(r: &mut Reader, model: Model) -> Result<NeuronRecord, ImageError> {
    let mut record = NeuronRecord {
        theta: r.f32()?,
        beta: r.f32()?,
        bias: r.f32()?,
        v_reset: r.f32()?,
        v_init: r.f32()?,
        refractory: r.u32()?,
        alpha: [r.f32()?, r.f32()?, r.f32()?],
        subtract: r.u32()? & 1 != 0,
        adaptation: [0.0; 2],
        izhikevich: [0.0; 4],
        chance: (0, 0, 0),
        conductance: [0.0; 4],
        rise: [0.0; 2],
    };
    match model {
        Model::Alif => record.adaptation = [r.f32()?, r.f32()?],
        Model::Izhikevich => record.izhikevich = [r.f32()?, r.f32()?, r.f32()?, r.f32()?],
        Model::LifProb => record.chance = (r.u64()?, r.u32()?, r.u64()?),
        Model::QuboNeuron => record.chance = (r.u64()?, r.u32()?, 0),
        Model::LifCond => record.conductance = [r.f32()?, r.f32()?, r.f32()?, r.f32()?],
        Model::LifAlpha => record.rise = [r.f32()?, r.f32()?],
        Model::Lif | Model::LifGain | Model::LifGated | Model::SpikeSource => {}
    }
    Ok(record)
}

/// The bytes of each region except header and state.
pub(super) fn regions(image: &PeImage) -> [Vec<u8>; 7] {
    let mut routing = Writer(Vec::new());
    routing.u32(image.routing_key);
    let (mut params, mut table, mut rows, mut stimulus) =
        (Writer(Vec::new()), Writer(Vec::new()), Writer(Vec::new()), Writer(Vec::new()));
    match &*image.body {
        Body::Neurons { model, params: p, table: entries, currents } => {
            params.values(p, |w, r| put_neuron(w, *model, r));
            if let Some(currents) = currents {
                put_currents(&mut stimulus, currents);
            }
            table.u32(entries.len() as u32);
            for e in entries {
                table.u32(e.key);
                table.u32(e.mask);
                table.u8(e.channel);
                table.u8(e.delay);
                let code = match &e.row {
                    Row::OneToOne { .. } => 0,
                    Row::RingShift { .. } => 1,
                    Row::AllToAll { .. } => 2,
                    Row::List { format: s2_proto::WeightFormat::Int8, .. } => 3,
                    Row::List { format: s2_proto::WeightFormat::Int21, .. } => 4,
                };
                table.u8(code);
                table.u8(0);
                table.i32(e.weight);
                match &e.row {
                    Row::OneToOne { offset } => {
                        table.i32(*offset);
                        (0..3).for_each(|_| table.u32(0));
                    }
                    Row::RingShift { src_start, post_start, pop_size, shift } => {
                        table.i32(*src_start as i32);
                        table.u32(*post_start);
                        table.u32(*pop_size);
                        table.u32(*shift);
                    }
                    Row::AllToAll { self_offset, allow_self } => {
                        table.i32(*self_offset);
                        table.u32(*allow_self as u32);
                        (0..2).for_each(|_| table.u32(0));
                    }
                    Row::List { format, rows: per_source } => {
                        // A word-aligned index of each source neuron's row, then the rows: a
                        // received spike finds its row in one step.
                        rows.0.resize(rows.0.len().next_multiple_of(4), 0);
                        let index = rows.0.len();
                        table.i32(index as i32);
                        table.u32(per_source.len() as u32);
                        (0..2).for_each(|_| table.u32(0));
                        rows.0.resize(index + 4 * per_source.len(), 0);
                        for (j, synapses) in per_source.iter().enumerate() {
                            let row = rows.0.len() as u32;
                            rows.0[index + 4 * j..index + 4 * j + 4].copy_from_slice(&row.to_le_bytes());
                            rows.u16(synapses.len() as u16);
                            for &(target, weight, delay) in synapses {
                                match format {
                                    s2_proto::WeightFormat::Int8 => {
                                        rows.u8(target);
                                        rows.u8(weight as u8);
                                        rows.u8(delay);
                                    }
                                    s2_proto::WeightFormat::Int21 => rows.u32(wide_synapse(target, weight, delay)),
                                }
                            }
                        }
                    }
                }
            }
        }
        Body::Sources { programs } => {
            stimulus.u32(programs.len() as u32);
            for program in programs {
                match program {
                    Program::Stored(spikes) => {
                        stimulus.u8(0);
                        stimulus.u32(spikes.len() as u32);
                        spikes.iter().for_each(|&s| stimulus.u32(s));
                    }
                    Program::Periodic(segments) => {
                        stimulus.u8(1);
                        stimulus.u32(segments.len() as u32);
                        for (from, to, isi, phase) in segments {
                            stimulus.u32(*from);
                            stimulus.u32(*to);
                            stimulus.values(isi, Writer::u32);
                            stimulus.values(phase, Writer::u32);
                        }
                    }
                    Program::Poisson { seed, start, stop, first, thresholds, refractory } => {
                        stimulus.u8(if refractory.is_some() { 3 } else { 2 });
                        stimulus.u64(*seed);
                        stimulus.u32(*start);
                        stimulus.u32(*stop);
                        stimulus.u32(*first);
                        stimulus.values(thresholds, Writer::u64);
                        if let Some(refractory) = refractory {
                            stimulus.values(refractory, Writer::u32);
                        }
                    }
                }
            }
        }
    }
    [timer_region(image), routing.0, params.0, table.0, rows.0, stimulus.0, recording_region(&image.recording)]
}

/// A neuron PE's currents (LAYOUT.md, "Stimulus"): their count, then each with its kind, its
/// targets and its values.
fn put_currents(w: &mut Writer, currents: &[Current]) {
    w.u32(currents.len() as u32);
    for current in currents {
        let kind = match current.source {
            CurrentSource::Steps(_) => 0,
            CurrentSource::Sine { .. } => 1,
            CurrentSource::Noise { .. } => 2,
        };
        w.u8(kind);
        w.u16(current.targets.len() as u16);
        current.targets.iter().for_each(|&t| w.u8(t));
        match &current.source {
            CurrentSource::Steps(changes) => {
                w.u32(changes.len() as u32);
                for &(tick, amplitude) in changes {
                    w.u32(tick);
                    w.f32(amplitude);
                }
            }
            &CurrentSource::Sine { amplitude, offset, frequency, phase, start, stop } => {
                w.f32(amplitude);
                w.f32(offset);
                [frequency, phase, start, stop].into_iter().for_each(|v| w.u32(v));
            }
            &CurrentSource::Noise { mean, stdev, seed, interval, start, stop, first } => {
                w.f32(mean);
                w.f32(stdev);
                w.u64(seed);
                [interval, start, stop, first].into_iter().for_each(|v| w.u32(v));
            }
        }
    }
}

fn get_currents(r: &mut Reader) -> Result<Vec<Current>, ImageError> {
    let count = r.u32()?;
    let mut currents = Vec::new();
    for _ in 0..count {
        let kind = r.u8()?;
        let targets = r.u16()?;
        let targets = (0..targets).map(|_| r.u8()).collect::<Result<_, _>>()?;
        let source = match kind {
            0 => {
                let changes = r.u32()?;
                if changes as usize > r.bytes.len().saturating_sub(r.at) / 8 {
                    return Err(ImageError::Truncated { region: r.region, offset: r.at });
                }
                CurrentSource::Steps((0..changes).map(|_| Ok((r.u32()?, r.f32()?))).collect::<Result<_, _>>()?)
            }
            1 => CurrentSource::Sine {
                amplitude: r.f32()?,
                offset: r.f32()?,
                frequency: r.u32()?,
                phase: r.u32()?,
                start: r.u32()?,
                stop: r.u32()?,
            },
            2 => CurrentSource::Noise {
                mean: r.f32()?,
                stdev: r.f32()?,
                seed: r.u64()?,
                interval: r.u32()?,
                start: r.u32()?,
                stop: r.u32()?,
                first: r.u32()?,
            },
            code => return Err(ImageError::BadCode { what: "current", code }),
        };
        currents.push(Current { targets, source });
    }
    Ok(currents)
}

pub(super) fn timer_region(image: &PeImage) -> Vec<u8> {
    image.steps.to_le_bytes().to_vec()
}

pub(super) fn recording_region(r: &Recording) -> Vec<u8> {
    let mut recording = Writer(Vec::new());
    recording.u8(r.spikes as u8);
    recording.u64(r.spike_address);
    recording.u64(r.voltage_address);
    recording.u64(r.count_address);
    recording.u16(r.voltages.len() as u16);
    r.voltages.iter().for_each(|&v| recording.u8(v));
    recording.0
}

/// Turn `bytes`, the encoding (laid out as `layout`) of `held_image`, into the encoding of
/// `image`, which differs from it at most in its run length and recording addresses: those two
/// regions are rewritten in place, the rest (tables, parameters) is not encoded again. Returns
/// the regions whose bytes changed; `None`, with `bytes` untouched, when the images differ in
/// more or a region would change its length.
pub fn patch_run(
    held_image: &PeImage,
    bytes: &mut [u8],
    layout: &Layout,
    image: &PeImage,
) -> Option<Vec<(Region, usize, usize)>> {
    if !held_image.same_but_run(image) {
        return None;
    }
    let fresh = [(Region::Timer, timer_region(image)), (Region::Recording, recording_region(&image.recording))];
    let mut places = Vec::with_capacity(fresh.len());
    for (region, new) in &fresh {
        let &(_, at, len) = layout.regions.iter().find(|r| r.0 == *region)?;
        if len != new.len() {
            return None;
        }
        places.push((*region, at, len));
    }
    let mut changed = Vec::new();
    for ((region, at, len), (_, new)) in places.into_iter().zip(&fresh) {
        if bytes[at..at + len] != new[..] {
            bytes[at..at + len].copy_from_slice(new);
            changed.push((region, at, len));
        }
    }
    Some(changed)
}

/// The layout of `image`: where each region lies in SRAM and how long it is.
pub fn layout(image: &PeImage) -> Layout {
    laid_out(image, &regions(image))
}

pub(super) fn laid_out(image: &PeImage, bytes: &[Vec<u8>; 7]) -> Layout {
    let mut regions_out = vec![(Region::Header, 0, HEADER_BYTES)];
    let mut at = HEADER_BYTES;
    for (region, bytes) in Region::ALL[1..8].iter().zip(bytes) {
        regions_out.push((*region, at, bytes.len()));
        at += bytes.len().next_multiple_of(4);
    }
    let state = STATE_BYTES_PER_PE
        + match &*image.body {
            Body::Neurons { model, currents, .. } => {
                let records = image.neurons as usize * record_bytes(*model);
                let driven = currents.as_ref().map_or(0, |c| records + c.len() * STATE_BYTES_PER_CURRENT);
                image.neurons as usize * STATE_BYTES_PER_NEURON + driven
            }
            Body::Sources { programs } => {
                let per_neuron = programs
                    .iter()
                    .filter(|p| matches!(p, Program::Periodic(_) | Program::Poisson { refractory: Some(_), .. }))
                    .count();
                (programs.len() + per_neuron * image.neurons as usize) * STATE_BYTES_PER_PROGRAM
            }
        };
    regions_out.push((Region::State, at, state));
    Layout { regions: regions_out }
}

/// The bytes the loader writes at SRAM offset 0.
pub fn encode(image: &PeImage) -> Vec<u8> {
    encode_laid_out(image).1
}

/// The image's layout and the bytes the loader writes at SRAM offset 0, each region built once.
pub fn encode_laid_out(image: &PeImage) -> (Layout, Vec<u8>) {
    let bytes = regions(image);
    let layout = laid_out(image, &bytes);
    let mut out = Writer(Vec::with_capacity(layout.written()));
    out.u32(IMAGE_MAGIC);
    out.u16(IMAGE_VERSION);
    out.u16(image.pe);
    let (kind, model) = match &*image.body {
        Body::Neurons { model, .. } => (0, model.definition().code),
        Body::Sources { .. } => (1, Model::SpikeSource.definition().code),
    };
    out.u8(kind);
    out.u8(model);
    out.u16(image.neurons);
    for &(_, offset, len) in &layout.regions {
        out.u32(offset as u32);
        out.u32(len as u32);
    }
    for ((_, offset, _), bytes) in layout.regions[1..8].iter().zip(bytes) {
        out.0.resize(*offset, 0);
        out.0.extend_from_slice(&bytes);
    }
    (layout, out.0)
}

/// Interpret an image read from SRAM (the emulator's view of a PE's memory).
pub fn decode(sram: &[u8]) -> Result<PeImage, ImageError> {
    let mut header = Reader { bytes: sram, at: 0, region: "header" };
    let magic = header.u32()?;
    if magic != IMAGE_MAGIC {
        return Err(ImageError::BadMagic(magic));
    }
    let version = header.u16()?;
    if version != IMAGE_VERSION {
        return Err(ImageError::BadVersion(version));
    }
    let pe = header.u16()?;
    let kind = header.u8()?;
    let model = model_of(header.u8()?)?;
    let neurons = header.u16()?;
    let mut spans = Vec::new();
    for _ in 0..9 {
        spans.push((header.u32()? as usize, header.u32()? as usize));
    }
    // In header order, disjoint (as `encode` writes them): the PE program refuses anything else.
    let mut previous_end = HEADER_BYTES;
    for (k, &(offset, len)) in spans.iter().enumerate().skip(1) {
        if offset < previous_end {
            return Err(ImageError::Overlap { region: Region::ALL[k].name(), offset });
        }
        previous_end = offset.saturating_add(len);
    }
    let region = |k: usize| -> Result<Reader<'_>, ImageError> {
        let (offset, len) = spans[k];
        let name = Region::ALL[k].name();
        let bytes = sram.get(offset..offset + len).ok_or(ImageError::Truncated { region: name, offset })?;
        Ok(Reader { bytes, at: 0, region: name })
    };
    let steps = region(1)?.u32()?;
    let mut routing = region(2)?;
    let routing_key = routing.u32()?;
    let body = match kind {
        0 => {
            let params = region(3)?.values(|r| get_neuron(r, model))?;
            let mut t = region(4)?;
            let rows = region(5)?;
            let mut table = Vec::new();
            for _ in 0..t.u32()? {
                let (key, mask, channel) = (t.u32()?, t.u32()?, t.u8()?);
                let (delay, code, _) = (t.u8()?, t.u8()?, t.u8()?);
                let weight = t.i32()?;
                let (a, b, c, d) = (t.i32()?, t.u32()?, t.u32()?, t.u32()?);
                let row = match code {
                    0 => Row::OneToOne { offset: a },
                    1 => Row::RingShift { src_start: a as u32, post_start: b, pop_size: c, shift: d },
                    2 => Row::AllToAll { self_offset: a, allow_self: b != 0 },
                    3 | 4 => {
                        let mut index = Reader { bytes: rows.bytes, at: a as usize, region: "synapse rows" };
                        let mut per_source = Vec::new();
                        let format =
                            if code == 3 { s2_proto::WeightFormat::Int8 } else { s2_proto::WeightFormat::Int21 };
                        for _ in 0..b {
                            let mut r = Reader { bytes: rows.bytes, at: index.u32()? as usize, region: "synapse rows" };
                            let count = r.u16()?;
                            let synapse = |r: &mut Reader| match format {
                                s2_proto::WeightFormat::Int8 => Ok((r.u8()?, r.u8()? as i8 as i32, r.u8()?)),
                                s2_proto::WeightFormat::Int21 => r.u32().map(of_wide_synapse),
                            };
                            per_source.push((0..count).map(|_| synapse(&mut r)).collect::<Result<_, _>>()?);
                        }
                        Row::List { format, rows: per_source }
                    }
                    _ => return Err(ImageError::BadCode { what: "row", code }),
                };
                table.push(TableEntry { key, mask, channel, weight, delay, row });
            }
            let mut stimulus = region(6)?;
            let currents = if stimulus.bytes.is_empty() { None } else { Some(get_currents(&mut stimulus)?) };
            Body::Neurons { model, params, table, currents }
        }
        1 => {
            let mut s = region(6)?;
            let mut programs = Vec::new();
            for _ in 0..s.u32()? {
                programs.push(match s.u8()? {
                    0 => {
                        let count = s.u32()?;
                        Program::Stored((0..count).map(|_| s.u32()).collect::<Result<_, _>>()?)
                    }
                    1 => {
                        let count = s.u32()?;
                        let mut segments = Vec::new();
                        for _ in 0..count {
                            let (from, to) = (s.u32()?, s.u32()?);
                            segments.push((from, to, s.values(Reader::u32)?, s.values(Reader::u32)?));
                        }
                        Program::Periodic(segments)
                    }
                    code @ (2 | 3) => Program::Poisson {
                        seed: s.u64()?,
                        start: s.u32()?,
                        stop: s.u32()?,
                        first: s.u32()?,
                        thresholds: s.values(Reader::u64)?,
                        refractory: if code == 3 { Some(s.values(Reader::u32)?) } else { None },
                    },
                    code => return Err(ImageError::BadCode { what: "program", code }),
                });
            }
            Body::Sources { programs }
        }
        code => return Err(ImageError::BadCode { what: "PE kind", code }),
    };
    let mut r = region(7)?;
    let spikes = r.u8()? != 0;
    let (spike_address, voltage_address, count_address) = (r.u64()?, r.u64()?, r.u64()?);
    let count = r.u16()?;
    let voltages = (0..count).map(|_| r.u8()).collect::<Result<_, _>>()?;
    Ok(PeImage {
        pe,
        neurons,
        steps,
        routing_key,
        body: std::sync::Arc::new(body),
        recording: Recording { spikes, voltages, spike_address, voltage_address, count_address },
    })
}
