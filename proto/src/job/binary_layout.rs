//! A job's serde: JSON by its fields; postcard by layout, the layout first, where layout 1 had
//! the job's `format` (always 1 then). Layout 1 is the one before reset modes and `alif`: nine
//! neuron parameters. Layout 2 is the layout, then the job's fields with `reset`, `alpha_adapt`,
//! `adapt_increment`, `a`, `b`, `c`, `d`, `firing_prob` and `seed` among the parameters and a
//! projection's `weights` format. Layout 3 adds the job's `placement` after its run settings.
//! Layout 4 adds `lif_cond`'s `e_exc`, `e_inh`, `g_unit_exc` and `g_unit_inh` to the parameters.
//! Layout 5 adds `lif_alpha`'s `rise_exc` and `rise_inh` to the parameters and the job's
//! injected `currents` after its placement.
//! A job of an older layout decodes to the job it always meant (the new parameters at their
//! defaults, no placement, no currents), so the jobs a store holds and older clients' submissions survive an
//! upgrade.

use super::*;
use serde::de::{self, SeqAccess, Visitor};
use serde::ser::SerializeStruct;

/// `$to { name: value, …, field: $from.field, … }`: the values given in brackets first, then
/// the fields listed, the others `..$rest`: a struct of one layout made from another's with one
/// list of the fields they share.
macro_rules! moved {
    ($from:ident => $to:ident { $([$($name:ident: $value:expr),*])? $($field:ident),* $(,)? } $(..$rest:expr)?) => {
        $to { $($($name: $value,)*)? $($field: $from.$field,)* $(..$rest)? }
    };
}
use serde::{Deserializer, Serializer};

/// The layout this build writes.
const LAYOUT: u32 = 5;

impl Serialize for Job {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        let binary = !serializer.is_human_readable();
        let placed = binary || !self.placement.is_empty();
        let injected = binary || !self.currents.is_empty();
        let fields = 5 + binary as usize + placed as usize + injected as usize;
        let mut job = serializer.serialize_struct("Job", fields)?;
        if binary {
            job.serialize_field("layout", &LAYOUT)?;
        }
        job.serialize_field("format", &self.format)?;
        job.serialize_field("name", &self.name)?;
        job.serialize_field("network", &self.network)?;
        job.serialize_field("stimulus", &self.stimulus)?;
        job.serialize_field("run", &self.run)?;
        if placed {
            job.serialize_field("placement", &self.placement)?;
        }
        if injected {
            job.serialize_field("currents", &self.currents)?;
        }
        job.end()
    }
}

/// A job as JSON writes it.
#[derive(Deserialize)]
#[serde(rename = "Job", deny_unknown_fields)]
struct Text {
    format: u32,
    #[serde(default)]
    name: String,
    network: Network,
    #[serde(default)]
    stimulus: Vec<SourceStimulus>,
    run: RunSettings,
    #[serde(default)]
    placement: Vec<Placement>,
    #[serde(default)]
    currents: Vec<CurrentInjection>,
}

impl<'de> Deserialize<'de> for Job {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        if deserializer.is_human_readable() {
            let Text { format, name, network, stimulus, run, placement, currents } = Text::deserialize(deserializer)?;
            return Ok(Job { format, name, network, stimulus, run, placement, currents });
        }
        // The fields of layout 5, of which older layouts have fewer: postcard's tuples take what
        // they are asked for, and the visitor asks only for its layout's.
        deserializer.deserialize_tuple(8, Binary)
    }
}

struct Binary;

impl<'de> Visitor<'de> for Binary {
    type Value = Job;

    fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        f.write_str("a job in postcard layout 1 to 5")
    }

    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Job, A::Error> {
        let missing = |k| de::Error::invalid_length(k, &"a job's fields");
        let layout: u32 = seq.next_element()?.ok_or_else(|| missing(0))?;
        let (format, network) = match layout {
            1 => {
                let name = seq.next_element()?.ok_or_else(|| missing(1))?;
                let network = seq.next_element::<frozen::Layout1>()?.ok_or_else(|| missing(2))?;
                (1, (name, Network::from(network)))
            }
            2 | 3 => {
                let format = seq.next_element()?.ok_or_else(|| missing(1))?;
                let name = seq.next_element()?.ok_or_else(|| missing(2))?;
                let network = seq.next_element::<frozen::Layout3>()?.ok_or_else(|| missing(3))?;
                (format, (name, Network::from(network)))
            }
            4 => {
                let format = seq.next_element()?.ok_or_else(|| missing(1))?;
                let name = seq.next_element()?.ok_or_else(|| missing(2))?;
                let network = seq.next_element::<frozen::Layout4>()?.ok_or_else(|| missing(3))?;
                (format, (name, Network::from(network)))
            }
            LAYOUT => {
                let format = seq.next_element()?.ok_or_else(|| missing(1))?;
                let name = seq.next_element()?.ok_or_else(|| missing(2))?;
                (format, (name, seq.next_element()?.ok_or_else(|| missing(3))?))
            }
            other => return Err(de::Error::custom(format!("job layout {other} is not one this build reads (1 to 5)"))),
        };
        let (name, network) = network;
        let stimulus = seq.next_element()?.ok_or_else(|| missing(4))?;
        let run = seq.next_element()?.ok_or_else(|| missing(5))?;
        let placement = if layout >= 3 { seq.next_element()?.ok_or_else(|| missing(6))? } else { Vec::new() };
        let currents = if layout >= 5 { seq.next_element()?.ok_or_else(|| missing(7))? } else { Vec::new() };
        Ok(Job { format, name, network, stimulus, run, placement, currents })
    }
}

/// The networks of older layouts: their populations' parameters, and layout 1's projections
/// without a weight format.
mod frozen {
    use super::super::{Connector, Model, Params as Current, PerNeuron, Receptor, Record, WeightFormat};
    use serde::Deserialize;

    /// Layout 1's network.
    pub(super) type Layout1 = Network<Params1, Projection1>;
    /// The network of layouts 2 and 3.
    pub(super) type Layout3 = Network<Params3, super::Projection>;
    /// The network of layout 4.
    pub(super) type Layout4 = Network<Params4, super::Projection>;

    #[derive(Deserialize)]
    #[cfg_attr(test, derive(serde::Serialize))]
    pub(super) struct Network<P, J> {
        pub(super) populations: Vec<Population<P>>,
        pub(super) projections: Vec<J>,
    }

    #[derive(Deserialize)]
    #[cfg_attr(test, derive(serde::Serialize))]
    pub(super) struct Population<P> {
        pub(super) name: String,
        pub(super) size: u32,
        pub(super) model: Model,
        pub(super) params: P,
        pub(super) record: Record,
    }

    /// Layout 1's projection: int8 weights only.
    #[derive(Deserialize)]
    #[cfg_attr(test, derive(serde::Serialize))]
    pub(super) struct Projection1 {
        pub(super) pre: String,
        pub(super) post: String,
        pub(super) receptor: Receptor,
        pub(super) connector: Connector,
    }

    impl From<Projection1> for super::Projection {
        fn from(p: Projection1) -> super::Projection {
            let Projection1 { pre, post, receptor, connector } = p;
            super::Projection { pre, post, receptor, connector, weights: WeightFormat::Int8 }
        }
    }

    /// Layout 1's parameters: without reset modes and adaptation.
    #[derive(Deserialize)]
    #[cfg_attr(test, derive(serde::Serialize))]
    pub(super) struct Params1 {
        pub(super) theta: PerNeuron<f32>,
        pub(super) beta: PerNeuron<f32>,
        pub(super) bias: PerNeuron<f32>,
        pub(super) refractory: PerNeuron<u32>,
        pub(super) alpha_exc: PerNeuron<f32>,
        pub(super) alpha_inh: PerNeuron<f32>,
        pub(super) alpha_gain: PerNeuron<f32>,
        pub(super) v_reset: PerNeuron<f32>,
        pub(super) v_init: PerNeuron<f32>,
    }

    impl From<Params1> for Current {
        fn from(p: Params1) -> Current {
            moved!(p => Current { theta, beta, bias, refractory, alpha_exc, alpha_inh, alpha_gain, v_reset, v_init }
                ..Current::default())
        }
    }

    /// The parameters of layouts 2 and 3: layout 1's, then these, without `lif_cond`'s (postcard
    /// writes a struct as its fields one after another, so layout 1's come first as they were).
    #[derive(Deserialize)]
    #[cfg_attr(test, derive(serde::Serialize))]
    pub(super) struct Params3 {
        pub(super) head: Params1,
        pub(super) reset: super::Reset,
        pub(super) alpha_adapt: PerNeuron<f32>,
        pub(super) adapt_increment: PerNeuron<f32>,
        pub(super) a: PerNeuron<f32>,
        pub(super) b: PerNeuron<f32>,
        pub(super) c: PerNeuron<f32>,
        pub(super) d: PerNeuron<f32>,
        pub(super) firing_prob: PerNeuron<f32>,
        pub(super) seed: u64,
    }

    impl From<Params3> for Current {
        fn from(p: Params3) -> Current {
            moved!(p => Current { reset, alpha_adapt, adapt_increment, a, b, c, d, firing_prob, seed }
                ..Current::from(p.head))
        }
    }

    /// The parameters of layout 4: layout 3's, then `lif_cond`'s.
    #[derive(Deserialize)]
    #[cfg_attr(test, derive(serde::Serialize))]
    pub(super) struct Params4 {
        pub(super) head: Params3,
        pub(super) e_exc: PerNeuron<f32>,
        pub(super) e_inh: PerNeuron<f32>,
        pub(super) g_unit_exc: PerNeuron<f32>,
        pub(super) g_unit_inh: PerNeuron<f32>,
    }

    impl From<Params4> for Current {
        fn from(p: Params4) -> Current {
            moved!(p => Current { e_exc, e_inh, g_unit_exc, g_unit_inh } ..Current::from(p.head))
        }
    }

    impl<P: Into<Current>, J: Into<super::Projection>> From<Network<P, J>> for super::Network {
        fn from(n: Network<P, J>) -> super::Network {
            let populations = n
                .populations
                .into_iter()
                .map(|p| super::Population {
                    name: p.name,
                    size: p.size,
                    model: p.model,
                    params: p.params.into(),
                    record: p.record,
                })
                .collect();
            super::Network { populations, projections: n.projections.into_iter().map(Into::into).collect() }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::codec;

    fn job() -> Job {
        codec::job_from_json(include_str!("../../../examples/wta5.json")).unwrap()
    }

    #[test]
    fn a_job_goes_through_postcard_and_json_unchanged() {
        let mut job = job();
        job.network.populations[1].params.reset = Reset::Subtract;
        job.network.populations[1].params.adapt_increment = 0.5.into();
        job.network.populations[1].params.e_exc = 2.5.into();
        job.network.populations[1].params.rise_inh = 0.75.into();
        assert_eq!(codec::from_postcard::<Job>(&codec::to_postcard(&job)).unwrap(), job);
        assert_eq!(codec::job_from_json(&codec::to_json(&job)).unwrap(), job);
        assert!(codec::to_json(&job).starts_with(r#"{"format":1,"#));
        // A job of another format keeps it, for validation to refuse.
        let future = Job { format: 7, ..job };
        assert_eq!(codec::from_postcard::<Job>(&codec::to_postcard(&future)).unwrap().format, 7);
    }

    /// `job`'s network in an older layout, each population's parameters and each projection
    /// written as it wrote them.
    fn frozen<P, J>(
        job: &Job,
        params: impl Fn(&Params) -> P,
        projection: impl Fn(&Projection) -> J,
    ) -> frozen::Network<P, J> {
        let populations = job
            .network
            .populations
            .iter()
            .map(|p| frozen::Population {
                name: p.name.clone(),
                size: p.size,
                model: p.model,
                params: params(&p.params),
                record: p.record.clone(),
            })
            .collect();
        frozen::Network { populations, projections: job.network.projections.iter().map(projection).collect() }
    }

    /// The parameters of layout 1.
    fn params_1(p: &Params) -> frozen::Params1 {
        use frozen::Params1;
        let p = p.clone();
        moved!(p => Params1 { theta, beta, bias, refractory, alpha_exc, alpha_inh, alpha_gain, v_reset, v_init })
    }

    /// The parameters of layouts 2 and 3.
    fn params_3(p: &Params) -> frozen::Params3 {
        use frozen::Params3;
        let p = p.clone();
        moved!(p => Params3 { [head: params_1(&p)] reset, alpha_adapt, adapt_increment, a, b, c, d, firing_prob, seed })
    }

    /// The bytes of a job as the releases before layout 2 wrote them.
    fn layout_1_bytes(job: &Job) -> Vec<u8> {
        #[derive(serde::Serialize)]
        struct Old<'a>(u32, &'a str, frozen::Layout1, &'a [SourceStimulus], &'a RunSettings);
        let network = frozen(job, params_1, |p| frozen::Projection1 {
            pre: p.pre.clone(),
            post: p.post.clone(),
            receptor: p.receptor,
            connector: p.connector.clone(),
        });
        codec::to_postcard(&Old(1, &job.name, network, &job.stimulus, &job.run))
    }

    #[test]
    fn a_job_stored_in_layout_1_decodes_to_the_same_job() {
        let job = job();
        let old = layout_1_bytes(&job);
        assert_ne!(old, codec::to_postcard(&job), "layout 2 adds parameters");
        assert_eq!(codec::from_postcard::<Job>(&old).unwrap(), job);
    }

    #[test]
    fn a_job_stored_in_layout_2_decodes_to_the_same_job_without_placement() {
        let job = job();
        #[derive(serde::Serialize)]
        struct Old<'a>(u32, u32, &'a str, frozen::Layout3, &'a [SourceStimulus], &'a RunSettings);
        let network = frozen(&job, params_3, Projection::clone);
        let old = codec::to_postcard(&Old(2, job.format, &job.name, network, &job.stimulus, &job.run));
        assert_eq!(codec::from_postcard::<Job>(&old).unwrap(), job);
    }

    #[test]
    fn a_job_stored_in_layout_3_decodes_to_the_same_job_with_its_placement() {
        let mut job = job();
        job.placement = vec![Placement { population: job.network.populations[1].name.clone(), max_neurons_per_pe: 2 }];
        job.network.populations[1].params.seed = 7;
        #[derive(serde::Serialize)]
        struct Old<'a>(u32, u32, &'a str, frozen::Layout3, &'a [SourceStimulus], &'a RunSettings, &'a [Placement]);
        let network = frozen(&job, params_3, Projection::clone);
        let old = codec::to_postcard(&Old(3, job.format, &job.name, network, &job.stimulus, &job.run, &job.placement));
        assert_ne!(old, codec::to_postcard(&job), "layout 4 adds parameters");
        assert_eq!(codec::from_postcard::<Job>(&old).unwrap(), job);
    }

    /// `examples/wta5.json` with a placement, population 1 resetting by subtraction, seed 7 and
    /// `firing_prob` 0.5, as the release before layout 4 wrote it (layout 3).
    const LAYOUT_3_JOB: [&str; 6] = [
        "030128352d6e6f64652077696e6e65722d74616b652d616c6c202870617065722c204669677572652034290203777461",
        "0500000000803f00000000000000000000000900ebeb6e3f00ebeb6e3f00000000000000000000000000000000000000",
        "00000000000000000ad7a33c00cdcc4c3e00000082c20000000040000000803f000101046b69636b0503000000803f00",
        "000000000000000000000000000000000000000000000000000000000000000000000000010000000000000000000000",
        "0ad7a33c00cdcc4c3e00000082c20000000040000000003f070000030377746103777461000004000003777461037774",
        "6101010a000000046b69636b03777461000018000001046b69636b010002010100030164c8013201046b69636b02",
    ];

    #[test]
    fn a_job_the_release_before_wrote_decodes_to_the_same_job() {
        let hex: String = LAYOUT_3_JOB.concat();
        let bytes: Vec<u8> =
            (0..hex.len()).step_by(2).map(|i| u8::from_str_radix(&hex[i..i + 2], 16).unwrap()).collect();
        assert_eq!(bytes[0], 3, "layout 3");
        let mut job = job();
        job.placement = vec![Placement { population: job.network.populations[1].name.clone(), max_neurons_per_pe: 2 }];
        job.network.populations[1].params.reset = Reset::Subtract;
        job.network.populations[1].params.seed = 7;
        job.network.populations[1].params.firing_prob = 0.5.into();
        assert_eq!(codec::from_postcard::<Job>(&bytes).unwrap(), job);
    }

    #[test]
    fn a_placement_goes_through_postcard_and_json() {
        let mut job = job();
        job.placement = vec![Placement { population: job.network.populations[1].name.clone(), max_neurons_per_pe: 2 }];
        assert_eq!(codec::from_postcard::<Job>(&codec::to_postcard(&job)).unwrap(), job);
        let json = codec::to_json(&job);
        assert!(json.contains(r#""placement":[{"population":"#), "{json}");
        assert_eq!(codec::job_from_json(&json).unwrap(), job);
        // Without one, JSON says nothing of placement.
        assert!(!codec::to_json(&Job { placement: Vec::new(), ..job }).contains("placement"));
    }

    /// The parameters of layout 4.
    fn params_4(p: &Params) -> frozen::Params4 {
        use frozen::Params4;
        let p = p.clone();
        moved!(p => Params4 { [head: params_3(&p)] e_exc, e_inh, g_unit_exc, g_unit_inh })
    }

    #[test]
    fn a_job_stored_in_layout_4_decodes_to_the_same_job_without_currents() {
        let mut job = job();
        job.network.populations[1].params.e_exc = 2.5.into();
        #[derive(serde::Serialize)]
        struct Old<'a>(u32, u32, &'a str, frozen::Layout4, &'a [SourceStimulus], &'a RunSettings, &'a [Placement]);
        let network = frozen(&job, params_4, Projection::clone);
        let old = codec::to_postcard(&Old(4, job.format, &job.name, network, &job.stimulus, &job.run, &job.placement));
        assert_ne!(old, codec::to_postcard(&job), "layout 5 adds parameters and currents");
        assert_eq!(codec::from_postcard::<Job>(&old).unwrap(), job);
    }

    #[test]
    fn currents_go_through_postcard_and_json() {
        let mut job = job();
        let name = job.network.populations[1].name.clone();
        let changes = vec![CurrentChange { step: 3, amplitude: 0.25 }, CurrentChange { step: 9, amplitude: 0.0 }];
        let sine = SineCurrent { amplitude: 0.5, offset: 0.1, frequency: 1 << 26, phase: 7, start: 2, stop: Some(40) };
        let noise = NoiseCurrent { mean: 0.5, stdev: 0.25, seed: 11, interval: 10, start: 0, stop: None };
        job.currents = [CurrentSource::Steps(changes), CurrentSource::Sine(sine), CurrentSource::Noise(noise)]
            .into_iter()
            .enumerate()
            .map(|(k, source)| CurrentInjection {
                population: name.clone(),
                neurons: (k != 1).then(|| vec![k as u32]),
                source,
            })
            .collect();
        assert_eq!(codec::from_postcard::<Job>(&codec::to_postcard(&job)).unwrap(), job);
        let json = codec::to_json(&job);
        assert!(json.contains(r#""currents":[{"population":"#), "{json}");
        assert_eq!(codec::job_from_json(&json).unwrap(), job);
        // Without any, JSON says nothing of currents.
        assert!(!codec::to_json(&Job { currents: Vec::new(), ..job }).contains("currents"));
    }

    #[test]
    fn an_unknown_layout_is_refused() {
        let mut bytes = codec::to_postcard(&job());
        assert_eq!(bytes[0], LAYOUT as u8);
        bytes[0] = LAYOUT as u8 + 1;
        assert!(codec::from_postcard::<Job>(&bytes).is_err());
    }
}
