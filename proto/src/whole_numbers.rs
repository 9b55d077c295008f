//! JSON's numbers as a JSON Schema reads them: `3.0` is the integer 3 (JSON has one kind of
//! number; a schema's `integer` takes either spelling), so an integer field takes it, as a client
//! generated from the API document may write it. A deserializer that wraps serde_json's and gives
//! every visitor a whole-number float (not −0, within 64 bits) as the integer it is; a float field
//! takes the integer as the same value, so no bit of a job changes. Postcard never passes here.

use serde::de::{self, DeserializeSeed, Deserializer, EnumAccess, MapAccess, SeqAccess, VariantAccess, Visitor};
use std::fmt;

/// `D`, with whole-number floats read as integers everywhere below it.
pub(crate) struct WholeNumbers<D>(pub(crate) D);

/// A visitor that sees the whole-number floats as integers.
struct Whole<V>(V);

/// A seed whose value is read through [`WholeNumbers`] too.
struct Seed<S>(S);

/// A sequence, map or enum whose parts are read through [`WholeNumbers`].
struct Access<A>(A);

/// The integer `v` is, if it is one: not −0 (an integer would lose its sign), whole, and within
/// the 64-bit ranges.
fn as_integer(v: f64) -> Option<Result<u64, i64>> {
    if v.fract() != 0.0 || (v == 0.0 && v.is_sign_negative()) {
        return None;
    }
    if (0.0..18_446_744_073_709_551_616.0).contains(&v) {
        Some(Ok(v as u64))
    } else if (-9_223_372_036_854_775_808.0..0.0).contains(&v) {
        Some(Err(v as i64))
    } else {
        None
    }
}

macro_rules! forward {
    ($($method:ident)*) => {$(
        fn $method<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, D::Error> {
            self.0.$method(Whole(visitor))
        }
    )*};
}

impl<'de, D: Deserializer<'de>> Deserializer<'de> for WholeNumbers<D> {
    type Error = D::Error;

    forward! {
        deserialize_any deserialize_bool deserialize_i8 deserialize_i16 deserialize_i32 deserialize_i64
        deserialize_i128 deserialize_u8 deserialize_u16 deserialize_u32 deserialize_u64 deserialize_u128
        deserialize_f32 deserialize_f64 deserialize_char deserialize_str deserialize_string
        deserialize_bytes deserialize_byte_buf deserialize_option deserialize_unit deserialize_seq
        deserialize_map deserialize_identifier deserialize_ignored_any
    }

    fn deserialize_unit_struct<V: Visitor<'de>>(self, name: &'static str, visitor: V) -> Result<V::Value, D::Error> {
        self.0.deserialize_unit_struct(name, Whole(visitor))
    }

    fn deserialize_newtype_struct<V: Visitor<'de>>(self, name: &'static str, visitor: V) -> Result<V::Value, D::Error> {
        self.0.deserialize_newtype_struct(name, Whole(visitor))
    }

    fn deserialize_tuple<V: Visitor<'de>>(self, len: usize, visitor: V) -> Result<V::Value, D::Error> {
        self.0.deserialize_tuple(len, Whole(visitor))
    }

    fn deserialize_tuple_struct<V: Visitor<'de>>(
        self,
        name: &'static str,
        len: usize,
        visitor: V,
    ) -> Result<V::Value, D::Error> {
        self.0.deserialize_tuple_struct(name, len, Whole(visitor))
    }

    fn deserialize_struct<V: Visitor<'de>>(
        self,
        name: &'static str,
        fields: &'static [&'static str],
        visitor: V,
    ) -> Result<V::Value, D::Error> {
        self.0.deserialize_struct(name, fields, Whole(visitor))
    }

    fn deserialize_enum<V: Visitor<'de>>(
        self,
        name: &'static str,
        variants: &'static [&'static str],
        visitor: V,
    ) -> Result<V::Value, D::Error> {
        self.0.deserialize_enum(name, variants, Whole(visitor))
    }

    fn is_human_readable(&self) -> bool {
        self.0.is_human_readable()
    }
}

macro_rules! pass {
    ($($method:ident: $ty:ty)*) => {$(
        fn $method<E: de::Error>(self, v: $ty) -> Result<Self::Value, E> {
            self.0.$method(v)
        }
    )*};
}

impl<'de, V: Visitor<'de>> Visitor<'de> for Whole<V> {
    type Value = V::Value;

    fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
        self.0.expecting(f)
    }

    pass! {
        visit_bool: bool visit_i8: i8 visit_i16: i16 visit_i32: i32 visit_i64: i64 visit_i128: i128
        visit_u8: u8 visit_u16: u16 visit_u32: u32 visit_u64: u64 visit_u128: u128 visit_f32: f32
        visit_char: char visit_str: &str visit_string: String visit_bytes: &[u8] visit_byte_buf: Vec<u8>
        visit_borrowed_str: &'de str visit_borrowed_bytes: &'de [u8]
    }

    fn visit_f64<E: de::Error>(self, v: f64) -> Result<Self::Value, E> {
        match as_integer(v) {
            Some(Ok(whole)) => self.0.visit_u64(whole),
            Some(Err(whole)) => self.0.visit_i64(whole),
            None => self.0.visit_f64(v),
        }
    }

    fn visit_none<E: de::Error>(self) -> Result<Self::Value, E> {
        self.0.visit_none()
    }

    fn visit_unit<E: de::Error>(self) -> Result<Self::Value, E> {
        self.0.visit_unit()
    }

    fn visit_some<D: Deserializer<'de>>(self, deserializer: D) -> Result<Self::Value, D::Error> {
        self.0.visit_some(WholeNumbers(deserializer))
    }

    fn visit_newtype_struct<D: Deserializer<'de>>(self, deserializer: D) -> Result<Self::Value, D::Error> {
        self.0.visit_newtype_struct(WholeNumbers(deserializer))
    }

    fn visit_seq<A: SeqAccess<'de>>(self, seq: A) -> Result<Self::Value, A::Error> {
        self.0.visit_seq(Access(seq))
    }

    fn visit_map<A: MapAccess<'de>>(self, map: A) -> Result<Self::Value, A::Error> {
        self.0.visit_map(Access(map))
    }

    fn visit_enum<A: EnumAccess<'de>>(self, data: A) -> Result<Self::Value, A::Error> {
        self.0.visit_enum(Access(data))
    }
}

impl<'de, S: DeserializeSeed<'de>> DeserializeSeed<'de> for Seed<S> {
    type Value = S::Value;

    fn deserialize<D: Deserializer<'de>>(self, deserializer: D) -> Result<S::Value, D::Error> {
        self.0.deserialize(WholeNumbers(deserializer))
    }
}

impl<'de, A: SeqAccess<'de>> SeqAccess<'de> for Access<A> {
    type Error = A::Error;

    fn next_element_seed<T: DeserializeSeed<'de>>(&mut self, seed: T) -> Result<Option<T::Value>, A::Error> {
        self.0.next_element_seed(Seed(seed))
    }

    fn size_hint(&self) -> Option<usize> {
        self.0.size_hint()
    }
}

impl<'de, A: MapAccess<'de>> MapAccess<'de> for Access<A> {
    type Error = A::Error;

    fn next_key_seed<K: DeserializeSeed<'de>>(&mut self, seed: K) -> Result<Option<K::Value>, A::Error> {
        self.0.next_key_seed(Seed(seed))
    }

    fn next_value_seed<V: DeserializeSeed<'de>>(&mut self, seed: V) -> Result<V::Value, A::Error> {
        self.0.next_value_seed(Seed(seed))
    }

    fn size_hint(&self) -> Option<usize> {
        self.0.size_hint()
    }
}

impl<'de, A: EnumAccess<'de>> EnumAccess<'de> for Access<A> {
    type Error = A::Error;
    type Variant = Access<A::Variant>;

    fn variant_seed<V: DeserializeSeed<'de>>(self, seed: V) -> Result<(V::Value, Self::Variant), A::Error> {
        self.0.variant_seed(Seed(seed)).map(|(value, variant)| (value, Access(variant)))
    }
}

impl<'de, A: VariantAccess<'de>> VariantAccess<'de> for Access<A> {
    type Error = A::Error;

    fn unit_variant(self) -> Result<(), A::Error> {
        self.0.unit_variant()
    }

    fn newtype_variant_seed<T: DeserializeSeed<'de>>(self, seed: T) -> Result<T::Value, A::Error> {
        self.0.newtype_variant_seed(Seed(seed))
    }

    fn tuple_variant<V: Visitor<'de>>(self, len: usize, visitor: V) -> Result<V::Value, A::Error> {
        self.0.tuple_variant(len, Whole(visitor))
    }

    fn struct_variant<V: Visitor<'de>>(
        self,
        fields: &'static [&'static str],
        visitor: V,
    ) -> Result<V::Value, A::Error> {
        self.0.struct_variant(fields, Whole(visitor))
    }
}

#[cfg(test)]
mod tests {
    use crate::codec::from_json;
    use crate::live::{Inject, LiveInput, LiveMessage};
    use crate::per_neuron::PerNeuron;
    use proptest::prelude::*;

    #[test]
    fn integer_fields_take_whole_floats_at_any_depth_and_nothing_else() {
        let message: LiveMessage = from_json(
            r#"{"seq": 3.0, "step": 7.0, "input": {"inject": {"population": "k", "neurons": [1.0, 2, 3e0]}}}"#,
        )
        .unwrap();
        assert_eq!((message.seq, message.step), (3, Some(7)));
        assert_eq!(message.input, LiveInput::Inject(Inject { population: "k".into(), neurons: vec![1, 2, 3] }));
        assert_eq!(from_json::<PerNeuron<u32>>("[4.0, 5]").unwrap(), PerNeuron::Each(vec![4, 5]));
        assert_eq!(from_json::<PerNeuron<u32>>("6.0").unwrap(), PerNeuron::Scalar(6));
        assert_eq!(from_json::<i32>("-2.0").unwrap(), -2);
        for bad in ["3.5", "-1.0", "4294967296.0", "1e300", "-0.0"] {
            assert!(from_json::<u32>(bad).is_err(), "{bad}");
        }
        // A float field keeps its sign and its bits.
        assert_eq!(from_json::<f32>("-0.0").unwrap().to_bits(), (-0.0f32).to_bits());
        assert_eq!(from_json::<Vec<f64>>("[1e300, 2.0]").unwrap(), vec![1e300, 2.0]);
    }

    proptest! {
        #[test]
        fn a_float_field_reads_the_same_bits_either_way(whole in any::<i64>(), scale in -30i32..30) {
            let value = whole as f64 * 2f64.powi(scale);
            let text = format!("{value:?}");
            let plain: f32 = serde_json::from_str(&text).unwrap();
            let through: f32 = from_json(&text).unwrap();
            prop_assert_eq!(plain.to_bits(), through.to_bits(), "{}", text);
            let plain: f64 = serde_json::from_str(&text).unwrap();
            let through: f64 = from_json(&text).unwrap();
            prop_assert_eq!(plain.to_bits(), through.to_bits(), "{}", text);
        }
    }
}
