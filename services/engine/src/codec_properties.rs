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
        let bits = |r: &RunResult| r.voltages.iter().map(|t| t.bits()).collect::<Vec<_>>();
        let from_json: RunResult = codec::from_json(&codec::to_json(&result)).unwrap();
        prop_assert_eq!(&from_json.batches, &result.batches);
        prop_assert_eq!(bits(&from_json), bits(&result));
        let from_postcard: RunResult = codec::from_postcard(&codec::to_postcard(&result)).unwrap();
        prop_assert_eq!(&from_postcard.batches, &result.batches);
        prop_assert_eq!(bits(&from_postcard), bits(&result));
        prop_assert_eq!(from_postcard.summary, result.summary);
    }
}
