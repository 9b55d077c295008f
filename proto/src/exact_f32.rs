//! Every binary32 value carried exactly through JSON: finite values as numbers (the shortest
//! decimal that reads back to the same bits), the others — ±infinity and NaN, which JSON has no
//! numbers for — as the string of their bit pattern, e.g. `"0x7f800000"` for +∞. Binary formats
//! (postcard) carry the raw values. Used with `#[serde(with = "crate::exact_f32")]` on `Vec<f32>`.

use serde::ser::SerializeSeq;
use serde::{Deserialize, Deserializer, Serializer};

/// One value as JSON has it, for the services' API document: a number, or for ±∞ and NaN the
/// string of its bit pattern.
#[cfg(feature = "openapi")]
#[derive(serde::Serialize, utoipa::ToSchema)]
#[serde(untagged)]
pub enum JsonF32 {
    /// A finite value.
    Number(f32),
    /// A non-finite value's bit pattern, e.g. `"0x7f800000"`.
    Bits(String),
}

/// One value as JSON has it: a number, or a bit-pattern string.
struct Exact(f32);

impl<'de> Deserialize<'de> for Exact {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Exact, D::Error> {
        struct Visitor;
        impl serde::de::Visitor<'_> for Visitor {
            type Value = Exact;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a number or a bit pattern such as \"0x7f800000\"")
            }
            // Decimals are read as binary64, then rounded to binary32 (MODEL.md, section 1).
            fn visit_f64<E: serde::de::Error>(self, v: f64) -> Result<Exact, E> {
                Ok(Exact(v as f32))
            }
            fn visit_i64<E: serde::de::Error>(self, v: i64) -> Result<Exact, E> {
                Ok(Exact(v as f64 as f32))
            }
            fn visit_u64<E: serde::de::Error>(self, v: u64) -> Result<Exact, E> {
                Ok(Exact(v as f64 as f32))
            }
            fn visit_str<E: serde::de::Error>(self, text: &str) -> Result<Exact, E> {
                text.strip_prefix("0x")
                    .filter(|hex| hex.len() == 8)
                    .and_then(|hex| u32::from_str_radix(hex, 16).ok())
                    .map(|bits| Exact(f32::from_bits(bits)))
                    .ok_or_else(|| E::custom(format!("{text:?} is neither a number nor a bit pattern 0xXXXXXXXX")))
            }
        }
        deserializer.deserialize_any(Visitor)
    }
}

/// The string a non-finite `value` is written as.
pub fn bit_string(value: f32) -> String {
    format!("{:#010x}", value.to_bits())
}

/// Write `values`; see the module.
pub fn serialize<S: Serializer>(values: &[f32], serializer: S) -> Result<S::Ok, S::Error> {
    if !serializer.is_human_readable() {
        return serde::Serialize::serialize(values, serializer);
    }
    let mut seq = serializer.serialize_seq(Some(values.len()))?;
    for value in values {
        if value.is_finite() {
            seq.serialize_element(value)?;
        } else {
            seq.serialize_element(&bit_string(*value))?;
        }
    }
    seq.end()
}

/// Read values written by [`serialize`].
pub fn deserialize<'de, D: Deserializer<'de>>(deserializer: D) -> Result<Vec<f32>, D::Error> {
    if !deserializer.is_human_readable() {
        return Vec::<f32>::deserialize(deserializer);
    }
    Ok(Vec::<Exact>::deserialize(deserializer)?.into_iter().map(|Exact(value)| value).collect())
}

#[cfg(test)]
mod tests {
    use proptest::prelude::*;

    #[derive(Debug, PartialEq, serde::Serialize, serde::Deserialize)]
    struct Trace {
        #[serde(with = "super")]
        values: Vec<f32>,
    }

    fn round_trip_bits(values: Vec<f32>) -> (Vec<u32>, Vec<u32>, Vec<u32>) {
        let bits = |t: &Trace| t.values.iter().map(|v| v.to_bits()).collect::<Vec<u32>>();
        let trace = Trace { values };
        let json: Trace = serde_json::from_str(&serde_json::to_string(&trace).unwrap()).unwrap();
        let postcard: Trace = postcard::from_bytes(&postcard::to_allocvec(&trace).unwrap()).unwrap();
        (bits(&trace), bits(&json), bits(&postcard))
    }

    #[test]
    fn every_class_of_f32_comes_back_with_its_bits() {
        let classes = [
            0.0f32,
            -0.0,
            f32::from_bits(1),           // the smallest subnormal
            f32::from_bits(0x007f_ffff), // the largest subnormal
            f32::MIN_POSITIVE,
            1.0,
            -0.1,
            f32::from_bits(0x3f00_0001), // the neighbour above 0.5
            f32::MAX,
            f32::MIN,
            f32::INFINITY,
            f32::NEG_INFINITY,
            f32::NAN,
            f32::from_bits(0xffc0_0001), // a negative NaN with a payload
            f32::from_bits(0x7f80_0001), // a signalling NaN
        ];
        let (original, json, postcard) = round_trip_bits(classes.to_vec());
        assert_eq!(json, original);
        assert_eq!(postcard, original);
        let text = serde_json::to_string(&Trace { values: vec![f32::INFINITY, -1.5, f32::NAN] }).unwrap();
        assert_eq!(text, r#"{"values":["0x7f800000",-1.5,"0x7fc00000"]}"#);
        assert!(serde_json::from_str::<Trace>(r#"{"values":["inf"]}"#).is_err());
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 20_000, ..ProptestConfig::default() })]
        #[test]
        fn any_bit_pattern_comes_back(bits in proptest::collection::vec(any::<u32>(), 1..8)) {
            let (original, json, postcard) = round_trip_bits(bits.into_iter().map(f32::from_bits).collect());
            prop_assert_eq!(&json, &original);
            prop_assert_eq!(&postcard, &original);
        }
    }
}
