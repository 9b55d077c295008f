//! A parameter that is either one value for a whole population or one value per neuron.

use serde::{Deserialize, Deserializer, Serialize, Serializer};

/// One value shared by every neuron of a population, or an array with one value per neuron.
///
/// In JSON it is written as a bare value (`0.9`) or an array (`[0.9, 0.8]`). Binary codecs such as
/// postcard are not self-describing, so there it is a tagged enum.
#[derive(Debug, Clone, PartialEq)]
pub enum PerNeuron<T> {
    /// One value for every neuron of the population.
    Scalar(T),
    /// One value per neuron, by neuron index; validation requires one entry per neuron.
    Each(Vec<T>),
}

impl<T: Copy> PerNeuron<T> {
    /// The value for neuron `index`; callers check lengths during validation.
    pub fn get(&self, index: usize) -> T {
        match self {
            PerNeuron::Scalar(value) => *value,
            PerNeuron::Each(values) => values[index],
        }
    }

    /// All values, each with its neuron index.
    pub fn values(&self) -> Box<dyn Iterator<Item = T> + '_> {
        match self {
            PerNeuron::Scalar(value) => Box::new(std::iter::once(*value)),
            PerNeuron::Each(values) => Box::new(values.iter().copied()),
        }
    }

    /// Length of the per-neuron array, `None` for a scalar.
    pub fn array_len(&self) -> Option<usize> {
        match self {
            PerNeuron::Scalar(_) => None,
            PerNeuron::Each(values) => Some(values.len()),
        }
    }

    /// Expand into one value per neuron.
    pub fn expand(&self, size: usize) -> Vec<T> {
        (0..size).map(|i| self.get(i)).collect()
    }
}

impl<T> From<T> for PerNeuron<T> {
    fn from(value: T) -> Self {
        PerNeuron::Scalar(value)
    }
}

#[derive(Serialize, Deserialize)]
#[serde(untagged)]
enum Readable<T> {
    Scalar(T),
    Each(Vec<T>),
}

#[derive(Serialize, Deserialize)]
enum Compact<T> {
    Scalar(T),
    Each(Vec<T>),
}

impl<T: Serialize + Clone> Serialize for PerNeuron<T> {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        // Borrowing would avoid the clone, but jobs are serialised rarely and arrays are small.
        if serializer.is_human_readable() {
            match self {
                PerNeuron::Scalar(v) => Readable::Scalar(v.clone()),
                PerNeuron::Each(v) => Readable::Each(v.clone()),
            }
            .serialize(serializer)
        } else {
            match self {
                PerNeuron::Scalar(v) => Compact::Scalar(v.clone()),
                PerNeuron::Each(v) => Compact::Each(v.clone()),
            }
            .serialize(serializer)
        }
    }
}

impl<'de, T: Deserialize<'de>> Deserialize<'de> for PerNeuron<T> {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        if deserializer.is_human_readable() {
            Ok(match Readable::deserialize(deserializer)? {
                Readable::Scalar(v) => PerNeuron::Scalar(v),
                Readable::Each(v) => PerNeuron::Each(v),
            })
        } else {
            Ok(match Compact::deserialize(deserializer)? {
                Compact::Scalar(v) => PerNeuron::Scalar(v),
                Compact::Each(v) => PerNeuron::Each(v),
            })
        }
    }
}

/// In JSON: one value (`T`) or an array of them.
#[cfg(feature = "openapi")]
fn one_or_each(
    value: utoipa::openapi::RefOr<utoipa::openapi::schema::Schema>,
) -> utoipa::openapi::RefOr<utoipa::openapi::schema::Schema> {
    use utoipa::openapi::schema::{ArrayBuilder, OneOfBuilder};
    OneOfBuilder::new()
        .item(value.clone())
        .item(ArrayBuilder::new().items(value))
        .description(Some("one value for every neuron, or an array with one value per neuron"))
        .into()
}

#[cfg(feature = "openapi")]
impl<T: utoipa::ToSchema> utoipa::ToSchema for PerNeuron<T> {}

/// The hook utoipa's derive calls for a generic field's schema (with `T`'s schema).
#[cfg(feature = "openapi")]
impl<T> utoipa::__dev::ComposeSchema for PerNeuron<T> {
    fn compose(
        generics: Vec<utoipa::openapi::RefOr<utoipa::openapi::schema::Schema>>,
    ) -> utoipa::openapi::RefOr<utoipa::openapi::schema::Schema> {
        one_or_each(generics.into_iter().next().unwrap_or_default())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn json_accepts_scalar_and_array() {
        let s: PerNeuron<f32> = serde_json::from_str("0.5").unwrap();
        assert_eq!(s, PerNeuron::Scalar(0.5));
        let a: PerNeuron<f32> = serde_json::from_str("[1, 2.5]").unwrap();
        assert_eq!(a, PerNeuron::Each(vec![1.0, 2.5]));
        assert_eq!(serde_json::to_string(&a).unwrap(), "[1.0,2.5]");
    }

    #[test]
    fn postcard_round_trip() {
        for value in [PerNeuron::Scalar(7u32), PerNeuron::Each(vec![1, 2, 3])] {
            let bytes = postcard::to_allocvec(&value).unwrap();
            let back: PerNeuron<u32> = postcard::from_bytes(&bytes).unwrap();
            assert_eq!(back, value);
        }
    }
}
