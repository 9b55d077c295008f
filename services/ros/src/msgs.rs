//! The ROS 2 messages the bridge speaks: serde types in CDR (ROS 2's wire format, through
//! `cdr-encoding`), each with its type description, from which its type hash is computed as
//! ROS 2 computes it (REP 2011, `RIHS01`: SHA-256 of the description's canonical JSON). The
//! standard types are those of `std_msgs`, `geometry_msgs` and `builtin_interfaces`; the two of
//! `s2gate_msgs` are in `services/ros/s2gate_msgs/msg/`.

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use sha2::Digest;

/// A field's type, as a type description names it (`type_description_interfaces/FieldType`).
#[derive(Debug, Clone, Copy)]
pub enum FieldType {
    /// `int32`.
    Int32,
    /// `uint32`.
    Uint32,
    /// `uint64`.
    Uint64,
    /// `float32`.
    Float32,
    /// `float64`.
    Float64,
    /// `string` (unbounded).
    String,
    /// Another message.
    Nested(&'static TypeDescription),
    /// An unbounded sequence of a primitive type or message.
    Sequence(&'static FieldType),
}

impl FieldType {
    /// The `type_id` of REP 2011: the element's id, plus 144 for an unbounded sequence.
    fn type_id(self) -> u32 {
        match self {
            FieldType::Nested(_) => 1,
            FieldType::Int32 => 6,
            FieldType::Uint32 => 7,
            FieldType::Uint64 => 9,
            FieldType::Float32 => 10,
            FieldType::Float64 => 11,
            FieldType::String => 17,
            FieldType::Sequence(element) => element.type_id() + 144,
        }
    }

    fn nested(self) -> Option<&'static TypeDescription> {
        match self {
            FieldType::Nested(description) => Some(description),
            FieldType::Sequence(element) => element.nested(),
            _ => None,
        }
    }
}

/// One field of a message.
#[derive(Debug, Clone, Copy)]
pub struct Field {
    /// Its name.
    pub name: &'static str,
    /// Its type.
    pub ty: FieldType,
}

/// A message type: its full name (`pkg/msg/Name`) and fields in their order.
#[derive(Debug)]
pub struct TypeDescription {
    /// `pkg/msg/Name`.
    pub name: &'static str,
    /// The fields, in their order.
    pub fields: &'static [Field],
}

impl TypeDescription {
    /// The type hash ROS 2 gives the type: `RIHS01_` and the SHA-256 of its canonical type
    /// description (the type and every type it refers to, those sorted by name) in lowercase hex.
    pub fn hash(&'static self) -> String {
        let mut referenced: Vec<&'static TypeDescription> = Vec::new();
        self.collect_referenced(&mut referenced);
        referenced.sort_by_key(|d| d.name);
        let references: Vec<String> = referenced.iter().map(|d| d.json()).collect();
        let canonical = format!(
            "{{\"type_description\": {}, \"referenced_type_descriptions\": [{}]}}",
            self.json(),
            references.join(", ")
        );
        let digest = sha2::Sha256::digest(canonical.as_bytes());
        let hex: String = digest.iter().map(|b| format!("{b:02x}")).collect();
        format!("RIHS01_{hex}")
    }

    fn collect_referenced(&'static self, into: &mut Vec<&'static TypeDescription>) {
        for nested in self.fields.iter().filter_map(|f| f.ty.nested()) {
            if !into.iter().any(|d| d.name == nested.name) {
                into.push(nested);
                nested.collect_referenced(into);
            }
        }
    }

    /// The description as REP 2011 serialises it: `json.dumps` with `", "` and `": "`.
    fn json(&self) -> String {
        let fields: Vec<String> = self
            .fields
            .iter()
            .map(|f| {
                format!(
                    "{{\"name\": \"{}\", \"type\": {{\"type_id\": {}, \"capacity\": 0, \"string_capacity\": 0, \"nested_type_name\": \"{}\"}}}}",
                    f.name,
                    f.ty.type_id(),
                    f.ty.nested().map_or("", |d| d.name)
                )
            })
            .collect();
        format!("{{\"type_name\": \"{}\", \"fields\": [{}]}}", self.name, fields.join(", "))
    }

    /// The DDS-style name rmw_zenoh puts in key expressions: `pkg::msg::dds_::Name_`.
    pub fn dds_name(&self) -> String {
        let (package_and_kind, name) = self.name.rsplit_once('/').unwrap_or(("", self.name));
        format!("{}::dds_::{name}_", package_and_kind.replace('/', "::"))
    }
}

/// A ROS 2 message: its type description, and CDR in and out.
pub trait Message: Serialize + DeserializeOwned {
    /// Its type.
    const TYPE: &'static TypeDescription;
}

/// The 4 bytes before a CDR body: encapsulation CDR little-endian, no options.
const CDR_LE: [u8; 4] = [0, 1, 0, 0];

/// Why a payload is not a message.
#[derive(Debug, thiserror::Error)]
pub enum CdrError {
    /// Shorter than its encapsulation header, or of another encapsulation.
    #[error("not a little-endian CDR payload (header {0:02x?})")]
    Encapsulation(Vec<u8>),
    /// The body does not decode as the message type.
    #[error("{0}")]
    Body(#[from] cdr_encoding::Error),
}

/// `message` as a ROS 2 payload: the encapsulation header, then its CDR body.
pub fn to_payload<M: Message>(message: &M) -> Vec<u8> {
    let mut payload = CDR_LE.to_vec();
    payload.extend(cdr_encoding::to_vec::<M, byteorder::LittleEndian>(message).expect("a message always serialises"));
    payload
}

/// The message a ROS 2 payload holds.
pub fn from_payload<M: Message>(payload: &[u8]) -> Result<M, CdrError> {
    match payload.split_at_checked(4) {
        Some((header, body)) if header == CDR_LE => Ok(cdr_encoding::from_bytes::<M, byteorder::LittleEndian>(body)?.0),
        _ => Err(CdrError::Encapsulation(payload.iter().take(4).copied().collect())),
    }
}

macro_rules! message {
    ($(#[$doc:meta])* $name:ident, $description:ident = $type_name:literal { $($(#[$field_doc:meta])* $field:ident: $rust:ty = $ty:expr),* $(,)? }) => {
        $(#[$doc])*
        #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
        pub struct $name {
            $($(#[$field_doc])* pub $field: $rust,)*
        }

        #[doc = concat!("The type of `", $type_name, "`.")]
        pub static $description: TypeDescription =
            TypeDescription { name: $type_name, fields: &[$(Field { name: stringify!($field), ty: $ty }),*] };

        impl Message for $name {
            const TYPE: &'static TypeDescription = &$description;
        }
    };
}

message!(
    /// `builtin_interfaces/msg/Time`.
    Time, TIME = "builtin_interfaces/msg/Time" {
        /// Seconds since the epoch.
        sec: i32 = FieldType::Int32,
        /// Nanoseconds within the second.
        nanosec: u32 = FieldType::Uint32,
    }
);

impl Time {
    /// The wall clock now.
    pub fn now() -> Time {
        let since = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap_or_default();
        Time { sec: since.as_secs() as i32, nanosec: since.subsec_nanos() }
    }
}

message!(
    /// `std_msgs/msg/Header`.
    Header, HEADER = "std_msgs/msg/Header" {
        /// When.
        stamp: Time = FieldType::Nested(&TIME),
        /// In which frame.
        frame_id: String = FieldType::String,
    }
);

message!(
    /// `geometry_msgs/msg/Point`.
    Point, POINT = "geometry_msgs/msg/Point" {
        /// x.
        x: f64 = FieldType::Float64,
        /// y.
        y: f64 = FieldType::Float64,
        /// z.
        z: f64 = FieldType::Float64,
    }
);

message!(
    /// `geometry_msgs/msg/PointStamped`.
    PointStamped, POINT_STAMPED = "geometry_msgs/msg/PointStamped" {
        /// When and in which frame.
        header: Header = FieldType::Nested(&HEADER),
        /// Where.
        point: Point = FieldType::Nested(&POINT),
    }
);

message!(
    /// `std_msgs/msg/MultiArrayDimension`.
    MultiArrayDimension, MULTI_ARRAY_DIMENSION = "std_msgs/msg/MultiArrayDimension" {
        /// What the dimension is.
        label: String = FieldType::String,
        /// Its length.
        size: u32 = FieldType::Uint32,
        /// Elements per step along it.
        stride: u32 = FieldType::Uint32,
    }
);

message!(
    /// `std_msgs/msg/MultiArrayLayout`.
    MultiArrayLayout, MULTI_ARRAY_LAYOUT = "std_msgs/msg/MultiArrayLayout" {
        /// The dimensions, outermost first.
        dim: Vec<MultiArrayDimension> = FieldType::Sequence(&FieldType::Nested(&MULTI_ARRAY_DIMENSION)),
        /// Elements before the first.
        data_offset: u32 = FieldType::Uint32,
    }
);

message!(
    /// `std_msgs/msg/UInt32MultiArray`.
    UInt32MultiArray, UINT32_MULTI_ARRAY = "std_msgs/msg/UInt32MultiArray" {
        /// How `data` is laid out.
        layout: MultiArrayLayout = FieldType::Nested(&MULTI_ARRAY_LAYOUT),
        /// The elements.
        data: Vec<u32> = FieldType::Sequence(&FieldType::Uint32),
    }
);

message!(
    /// `std_msgs/msg/String`.
    StringMessage, STRING = "std_msgs/msg/String" {
        /// The text.
        data: String = FieldType::String,
    }
);

message!(
    /// `std_msgs/msg/Float32`.
    Float32, FLOAT32 = "std_msgs/msg/Float32" {
        /// The value.
        data: f32 = FieldType::Float32,
    }
);

message!(
    /// `s2gate_msgs/msg/PolarState`: a live sequence generator's decoded state after a batch.
    PolarState, POLAR_STATE = "s2gate_msgs/msg/PolarState" {
        /// The wall clock when the state was decoded, in the bridge's frame.
        header: Header = FieldType::Nested(&HEADER),
        /// The job's step at the end of the batch.
        step: u32 = FieldType::Uint32,
        /// The active WTA node.
        node: u32 = FieldType::Uint32,
        /// Its angle, 2π·node/N.
        phi: f64 = FieldType::Float64,
        /// The radius, the readout's rate over the largest.
        r: f64 = FieldType::Float64,
    }
);

message!(
    /// `s2gate_msgs/msg/SpikeBatch`: a job's spikes of steps `[step_start, step_end)`, one
    /// spike per index of the three arrays.
    SpikeBatch, SPIKE_BATCH = "s2gate_msgs/msg/SpikeBatch" {
        /// The wall clock when the batch was published.
        header: Header = FieldType::Nested(&HEADER),
        /// The batch's sequence number: 0, 1, 2, … without gaps.
        seq: u64 = FieldType::Uint64,
        /// First step covered.
        step_start: u32 = FieldType::Uint32,
        /// End of the steps covered (exclusive).
        step_end: u32 = FieldType::Uint32,
        /// Each spike's step.
        steps: Vec<u32> = FieldType::Sequence(&FieldType::Uint32),
        /// Each spike's population, by its index in the network.
        populations: Vec<u32> = FieldType::Sequence(&FieldType::Uint32),
        /// Each spike's neuron within its population.
        neurons: Vec<u32> = FieldType::Sequence(&FieldType::Uint32),
    }
);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn type_hashes_are_those_ros_2_gives_the_standard_types() {
        // As `ros2 topic info -v` and rosidl's generated type descriptions give them (Jazzy).
        let known = [
            (&POINT_STAMPED, "RIHS01_4c0296af86e01e562e9e0405d138a01537247580076c58ea38d7923ac1045897"),
            (&POINT, "RIHS01_6963084842a9b04494d6b2941d11444708d892da2f4b09843b9c43f42a7f6881"),
            (&HEADER, "RIHS01_f49fb3ae2cf070f793645ff749683ac6b06203e41c891e17701b1cb597ce6a01"),
            (&TIME, "RIHS01_b106235e25a4c5ed35098aa0a61a3ee9c9b18d197f398b0e4206cea9acf9c197"),
            (&UINT32_MULTI_ARRAY, "RIHS01_6c2577c7ad3cbdcc2164a41c12f1d5ad314ea320f3fb1ee47e78019fe16bb5b0"),
            (&MULTI_ARRAY_LAYOUT, "RIHS01_4c66e6f78e740ac103a94cf63259f968e48c617e7699e829b63c21a5cb50dac6"),
            (&MULTI_ARRAY_DIMENSION, "RIHS01_5e773a60a4c7fc8a54985f307c7837aa2994252a126c301957a24e31282c9cbe"),
            (&STRING, "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"),
            (&FLOAT32, "RIHS01_7170d3d8f841f7be3172ce5f4f59f3a4d7f63b0447e8b33327601ad64d83d6e2"),
        ];
        for (description, hash) in known {
            assert_eq!(description.hash(), hash, "{}", description.name);
        }
        assert_eq!(POINT_STAMPED.dds_name(), "geometry_msgs::msg::dds_::PointStamped_");
    }

    fn hex(bytes: &[u8]) -> String {
        bytes.iter().map(|b| format!("{b:02x}")).collect()
    }

    #[test]
    fn payloads_are_the_cdr_bytes_ros_2_sends() {
        // As rosbags' serialize_cdr writes them (and rmw_zenoh's FastCDR).
        let point = PointStamped {
            header: Header { stamp: Time { sec: 1, nanosec: 2 }, frame_id: "s2".into() },
            point: Point { x: 0.5, y: -1.0, z: 0.0 },
        };
        assert_eq!(
            hex(&to_payload(&point)),
            "0001000001000000020000000300000073320000000000000000e03f000000000000f0bf0000000000000000"
        );
        assert_eq!(hex(&to_payload(&StringMessage { data: "hi".into() })), "0001000003000000686900");
        assert_eq!(hex(&to_payload(&Float32 { data: 1.5 })), "000100000000c03f");
        let array = UInt32MultiArray {
            layout: MultiArrayLayout {
                dim: vec![MultiArrayDimension { label: "x".into(), size: 3, stride: 3 }],
                data_offset: 0,
            },
            data: vec![1, 2, 3],
        };
        assert_eq!(
            hex(&to_payload(&array)),
            "0001000001000000020000007800000003000000030000000000000003000000010000000200000003000000"
        );
        assert_eq!(from_payload::<PointStamped>(&to_payload(&point)).unwrap(), point);
        assert!(matches!(from_payload::<Float32>(&[0, 0, 0, 0, 1, 2, 3, 4]), Err(CdrError::Encapsulation(_))));
        assert!(from_payload::<PointStamped>(&[0, 1, 0, 0, 1]).is_err());
    }

    /// The fields of a `.msg` file: (type, name) per line, comments and blank lines left out.
    fn msg_fields(text: &str) -> Vec<(String, String)> {
        text.lines()
            .map(|line| line.split('#').next().unwrap_or_default().trim())
            .filter(|line| !line.is_empty())
            .map(|line| {
                let (ty, name) = line.split_once(char::is_whitespace).expect("type and name");
                (ty.to_string(), name.trim().to_string())
            })
            .collect()
    }

    fn msg_type(ty: FieldType) -> String {
        match ty {
            FieldType::Int32 => "int32".into(),
            FieldType::Uint32 => "uint32".into(),
            FieldType::Uint64 => "uint64".into(),
            FieldType::Float32 => "float32".into(),
            FieldType::Float64 => "float64".into(),
            FieldType::String => "string".into(),
            FieldType::Nested(d) => d.name.replace("/msg/", "/"),
            FieldType::Sequence(element) => format!("{}[]", msg_type(*element)),
        }
    }

    #[test]
    fn the_s2gate_msgs_package_defines_the_types_the_bridge_sends() {
        for (description, text) in [
            (&POLAR_STATE, include_str!("../s2gate_msgs/msg/PolarState.msg")),
            (&SPIKE_BATCH, include_str!("../s2gate_msgs/msg/SpikeBatch.msg")),
        ] {
            let ours: Vec<(String, String)> =
                description.fields.iter().map(|f| (msg_type(f.ty), f.name.to_string())).collect();
            assert_eq!(msg_fields(text), ours, "{}", description.name);
            assert!(description.hash().starts_with("RIHS01_"));
        }
    }
}
