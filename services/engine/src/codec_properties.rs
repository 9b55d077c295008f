//! Codec laws over random jobs and their results: decode(encode(x)) == x for JSON and postcard.

use crate::testgen::{jobs, Shape};
use crate::{run, FastEngine};
use proptest::prelude::*;
use s2_proto::{codec, Job, Limits, RunResult};

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    #[test]
    fn jobs_round_trip(job in jobs(Shape::default())) {
        let json = codec::to_json(&job);
        prop_assert_eq!(&codec::job_from_json(&json).unwrap(), &job);
        let bytes = codec::to_postcard(&job);
        prop_assert_eq!(&codec::from_postcard::<Job>(&bytes).unwrap(), &job);
    }

    #[test]
    fn results_round_trip(job in jobs(Shape::default())) {
        let result = run(&mut FastEngine::new(&s2_proto::validate(&job, &Limits::default()).unwrap()), &job);
        let bits = |r: &RunResult| r.voltages.iter().map(s2_proto::VoltageTrace::bits).collect::<Vec<_>>();
        let from_json: RunResult = codec::from_json(&codec::to_json(&result)).unwrap();
        prop_assert_eq!(&from_json.batches, &result.batches);
        prop_assert_eq!(bits(&from_json), bits(&result));
        let from_postcard: RunResult = codec::from_postcard(&codec::to_postcard(&result)).unwrap();
        prop_assert_eq!(&from_postcard.batches, &result.batches);
        prop_assert_eq!(bits(&from_postcard), bits(&result));
        prop_assert_eq!(from_postcard.summary, result.summary);
    }
}

/// The model's corners of MODEL.md section 1 and 6, each with its test vector, on both CPU
/// engines and through JSON.
mod model_corners {
    use crate::{run, FastEngine, ReferenceEngine};
    use s2_proto::{codec, Job, Limits, RunResult};

    fn both(text: &str) -> (Job, RunResult) {
        let job = codec::job_from_json(text).unwrap();
        let valid = s2_proto::validate(&job, &Limits::default()).unwrap();
        let fast = run(&mut FastEngine::new(&valid), &job);
        let reference = run(&mut ReferenceEngine::new(&valid), &job);
        let bits = |r: &RunResult| r.voltages.iter().map(s2_proto::VoltageTrace::bits).collect::<Vec<_>>();
        assert_eq!((&fast.batches, bits(&fast)), (&reference.batches, bits(&reference)));
        (job, fast)
    }

    #[test]
    fn a_decimal_is_read_through_binary64() {
        let (job, _) = both(
            r#"{"format":1,"network":{"populations":[{"name":"n","size":1,"model":"lif","params":{"theta":0.50000002980232244}}]},"run":{"steps":1}}"#,
        );
        let s2_proto::PerNeuron::Scalar(theta) = job.network.populations[0].params.theta else { panic!() };
        assert_eq!(theta.to_bits(), 0x3f00_0000);
        assert_eq!("0.50000002980232244".parse::<f32>().unwrap().to_bits(), 0x3f00_0001, "a direct rounding differs");
    }

    #[test]
    fn a_membrane_that_overflows_goes_to_minus_infinity_and_keeps_its_bits_in_json() {
        let (_, result) = both(
            r#"{"format":1,"network":{"populations":[{"name":"n","size":1,"model":"lif","params":{"bias":-3.4e38,"beta":0.5},"record":{"voltages":"all"}}]},"run":{"steps":3}}"#,
        );
        let expected = [(-3.4e38f32).to_bits(), f32::NEG_INFINITY.to_bits(), f32::NEG_INFINITY.to_bits()];
        assert_eq!(result.voltages[0].bits(), expected);
        let json = codec::to_json(&result);
        assert!(json.contains(r#""0xff800000""#), "{json}");
        assert_eq!(codec::from_json::<RunResult>(&json).unwrap().voltages[0].bits(), expected);
    }

    #[test]
    fn start_plus_phase_past_u32_never_wraps_and_entries_of_one_population_combine() {
        let (_, result) = both(
            r#"{"format":1,"network":{"populations":[{"name":"s","size":2,"model":"spike_source","record":{"spikes":true}}]},
               "stimulus":[
                 {"population":"s","generators":[{"periodic":{"isi":1,"phase":1,"start":4294967295}}]},
                 {"population":"s","generators":[{"times":[{"neuron":0,"steps":[1]}]}]},
                 {"population":"s","generators":[{"times":[{"neuron":1,"steps":[2]},{"neuron":0,"steps":[1]}]}]}],
               "run":{"steps":4}}"#,
        );
        let spikes: Vec<(u32, u32)> = result.spikes().map(|s| (s.step, s.neuron)).collect();
        assert_eq!(spikes, [(1, 0), (2, 1)]);
    }

    #[test]
    fn all_to_all_leaves_out_i_to_i_unless_allowed() {
        let job = codec::job_from_json(
            r#"{"format":1,"network":{"populations":[{"name":"n","size":2,"model":"lif"}],
               "projections":[{"pre":"n","post":"n","receptor":"exc","connector":{"all_to_all":{"weight":1}}}]},"run":{"steps":1}}"#,
        )
        .unwrap();
        let s2_proto::Connector::AllToAll(all) = &job.network.projections[0].connector else { panic!() };
        assert!(!all.allow_self);
    }
}
