//! rmw_zenoh's naming of ROS 2 entities in zenoh (its `docs/design.md` and
//! `liveliness_utils.cpp`): the key expression a topic's data travels on, and the liveliness
//! tokens that make a node and its publishers and subscriptions visible to `ros2 node list`
//! and `ros2 topic list`.
//!
//! - data: `<domain>/<topic without its outer slashes>/<pkg::msg::dds_::Type_>/<RIHS01_hash>`;
//! - node: `@ros2_lv/<domain>/<zid>/<nid>/<nid>/NN/<enclave>/<namespace>/<node>`;
//! - publisher (`MP`) or subscription (`MS`): the node's fields with the entity's own id, then
//!   `/<topic>/<type>/<hash>/<qos>`; names mangled (`/` → `%`).

use crate::msgs::TypeDescription;

/// What an entity is, as its liveliness token says.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EntityKind {
    /// A node (`NN`).
    Node,
    /// A publisher (`MP`).
    Publisher,
    /// A subscription (`MS`).
    Subscription,
}

impl EntityKind {
    fn code(self) -> &'static str {
        match self {
            EntityKind::Node => "NN",
            EntityKind::Publisher => "MP",
            EntityKind::Subscription => "MS",
        }
    }
}

/// The quality of service of a publisher or subscription, as far as the bridge uses it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Qos {
    /// Reliable (else best effort).
    pub reliable: bool,
    /// Transient local (late subscribers get the last `depth` samples); else volatile.
    pub transient_local: bool,
    /// Samples kept (history keep-last).
    pub depth: u32,
}

impl Qos {
    /// ROS 2's default for topics: reliable, volatile, keep the last 10.
    pub const TOPIC: Qos = Qos { reliable: true, transient_local: false, depth: 10 };
    /// A latched topic: reliable, transient local, the last sample kept for late subscribers.
    pub const LATCHED: Qos = Qos { reliable: true, transient_local: true, depth: 1 };

    /// rmw_zenoh's depth when a profile says none, written as an empty field.
    const DEFAULT_DEPTH: u32 = 42;

    /// The QoS as rmw_zenoh writes it in a token (`qos_to_keyexpr`):
    /// `reliability:durability:history,depth:deadline:lifespan:liveliness`, each field empty
    /// where it is rmw_zenoh's default (reliable, volatile, keep-last, infinite durations,
    /// automatic liveliness), e.g. `::,10:,:,:,,`.
    pub fn token_field(self) -> String {
        let reliability = if self.reliable { "" } else { "2" };
        let durability = if self.transient_local { "1" } else { "" };
        let depth = if self.depth == Self::DEFAULT_DEPTH { String::new() } else { self.depth.to_string() };
        format!("{reliability}:{durability}:,{depth}:,:,:,,")
    }
}

/// Why a name is not a ROS 2 name.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum NameError {
    /// A node name: letters, digits and `_`, not starting with a digit.
    #[error("node name {0:?}: ROS 2 names are letters, digits and _, and do not start with a digit")]
    Node(String),
    /// A namespace: `/` or `/`-separated names.
    #[error("namespace {0:?}: `/` or names each after a `/`, e.g. /robots/arm")]
    Namespace(String),
}

fn is_token(name: &str) -> bool {
    name.chars().next().is_some_and(|c| c.is_ascii_alphabetic() || c == '_')
        && name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
}

/// Where a node is in the ROS 2 graph: its domain, namespace, name and the zenoh session it
/// lives in.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NodeName {
    /// `ROS_DOMAIN_ID`.
    pub domain: u32,
    /// `/` or `/a/b`.
    pub namespace: String,
    /// The node's name.
    pub name: String,
    /// The zenoh session's id (`ZenohId` as zenoh writes it: lowercase hex).
    pub zid: String,
    /// The node's id within its context.
    pub id: u32,
}

impl NodeName {
    /// A node `name` in `namespace` of `domain`, in the session `zid`, checked.
    pub fn new(domain: u32, namespace: &str, name: &str, zid: &str) -> Result<NodeName, NameError> {
        if !is_token(name) {
            return Err(NameError::Node(name.into()));
        }
        let namespace_ok = namespace == "/"
            || (namespace.starts_with('/') && namespace[1..].split('/').all(is_token) && !namespace.ends_with('/'));
        if !namespace_ok {
            return Err(NameError::Namespace(namespace.into()));
        }
        Ok(NodeName { domain, namespace: namespace.into(), name: name.into(), zid: zid.into(), id: 0 })
    }

    /// A topic name resolved as ROS 2 resolves it for this node: `~/leaf` is private
    /// (`/<namespace>/<node>/leaf`), `/a/b` absolute, `a/b` relative to the namespace.
    pub fn resolve(&self, topic: &str) -> String {
        let namespace = self.namespace.trim_end_matches('/');
        match topic.strip_prefix("~/") {
            Some(leaf) => format!("{namespace}/{}/{leaf}", self.name),
            None if topic.starts_with('/') => topic.to_string(),
            None => format!("{namespace}/{topic}"),
        }
    }

    /// The node's liveliness token (enclave `/`, the default).
    pub fn token(&self) -> String {
        self.entity_prefix(self.id, EntityKind::Node)
    }

    fn entity_prefix(&self, id: u32, kind: EntityKind) -> String {
        format!(
            "@ros2_lv/{}/{}/{}/{id}/{}/{}/{}/{}",
            self.domain,
            self.zid,
            self.id,
            kind.code(),
            mangle("/"),
            mangle(&self.namespace),
            mangle(&self.name)
        )
    }

    /// The liveliness token of the node's publisher or subscription `id` on `topic` (fully
    /// qualified) of `ty`, with `qos`.
    pub fn endpoint_token(
        &self,
        id: u32,
        kind: EntityKind,
        topic: &str,
        ty: &'static TypeDescription,
        qos: Qos,
    ) -> String {
        format!(
            "{}/{}/{}/{}/{}",
            self.entity_prefix(id, kind),
            mangle(topic),
            mangle(&ty.dds_name()),
            mangle(&ty.hash()),
            qos.token_field()
        )
    }

    /// The key expression the data of `topic` (fully qualified) of `ty` travels on.
    pub fn data_key(&self, topic: &str, ty: &'static TypeDescription) -> String {
        let inner = topic.strip_prefix('/').unwrap_or(topic);
        let inner = inner.strip_suffix('/').unwrap_or(inner);
        format!("{}/{inner}/{}/{}", self.domain, ty.dds_name(), ty.hash())
    }
}

/// A name as a token chunk: every `/` a `%`.
fn mangle(name: &str) -> String {
    name.replace('/', "%")
}

/// An entity's global id as rmw_zenoh makes it: the XXH3-128 of its liveliness token, its low
/// then its high 64 bits, each little-endian.
pub fn gid(token: &str) -> [u8; 16] {
    xxhash_rust::xxh3::xxh3_128(token.as_bytes()).to_le_bytes()
}

/// The attachment of every sample rmw_zenoh publishes: the publisher's sequence number (from 1),
/// the source time in nanoseconds since the epoch, and the publisher's GID, serialised with
/// zenoh's serializer as rmw_zenoh does.
pub fn attachment(seq: i64, source_ns: i64, gid: &[u8; 16]) -> Vec<u8> {
    zenoh_ext::z_serialize(&(seq, source_ns, *gid)).to_bytes().into_owned()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msgs::{POINT_STAMPED, STRING};

    #[test]
    fn keys_and_tokens_are_rmw_zenohs() {
        let node = NodeName::new(0, "/", "s2gate_bridge", "aac3178e146ba6f1fc6e6a4085e77f21").unwrap();
        assert_eq!(node.token(), "@ros2_lv/0/aac3178e146ba6f1fc6e6a4085e77f21/0/0/NN/%/%/s2gate_bridge");
        let topic = "/s2/polar";
        let hash = "RIHS01_4c0296af86e01e562e9e0405d138a01537247580076c58ea38d7923ac1045897";
        assert_eq!(
            node.endpoint_token(1, EntityKind::Publisher, topic, &POINT_STAMPED, Qos::TOPIC),
            format!("@ros2_lv/0/aac3178e146ba6f1fc6e6a4085e77f21/0/1/MP/%/%/s2gate_bridge/%s2%polar/geometry_msgs::msg::dds_::PointStamped_/{hash}/::,10:,:,:,,")
        );
        assert_eq!(
            node.data_key(topic, &POINT_STAMPED),
            format!("0/s2/polar/geometry_msgs::msg::dds_::PointStamped_/{hash}")
        );
        // design.md's example of a talker's data key.
        let robot = NodeName::new(0, "/robot1", "talker", "1").unwrap();
        assert_eq!(
            robot.data_key("/robot1/chatter", &STRING),
            "0/robot1/chatter/std_msgs::msg::dds_::String_/RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"
        );
        assert_eq!(robot.resolve("~/polar"), "/robot1/talker/polar");
        assert_eq!(robot.resolve("chatter"), "/robot1/chatter");
        assert_eq!(robot.resolve("/s2gate/speed"), "/s2gate/speed");
        assert_eq!(NodeName::new(7, "/", "s2gate", "1").unwrap().resolve("~/status"), "/s2gate/status");
    }

    #[test]
    fn qos_fields_are_empty_where_rmw_zenoh_has_its_default() {
        assert_eq!(Qos::TOPIC.token_field(), "::,10:,:,:,,");
        assert_eq!(Qos { depth: 7, ..Qos::TOPIC }.token_field(), "::,7:,:,:,,");
        assert_eq!(Qos::LATCHED.token_field(), ":1:,1:,:,:,,");
        assert_eq!(Qos { reliable: false, depth: 5, ..Qos::TOPIC }.token_field(), "2::,5:,:,:,,");
        assert_eq!(Qos { depth: 42, ..Qos::TOPIC }.token_field(), "::,:,:,:,,");
    }

    #[test]
    fn names_are_ros_2_names() {
        assert!(NodeName::new(0, "/robots/arm_1", "s2gate", "1").is_ok());
        for (namespace, name) in
            [("/", "2fast"), ("/", "a-b"), ("/", ""), ("robots", "x"), ("/robots/", "x"), ("//x", "x")]
        {
            assert!(NodeName::new(0, namespace, name, "1").is_err(), "{namespace} {name}");
        }
    }

    #[test]
    fn attachments_are_the_33_bytes_rmw_zenoh_sends() {
        let id = [7u8; 16];
        let bytes = attachment(3, 0x0102_0304_0506_0708, &id);
        let mut expected = 3i64.to_le_bytes().to_vec();
        expected.extend(0x0102_0304_0506_0708i64.to_le_bytes());
        expected.push(16);
        expected.extend(id);
        assert_eq!(bytes, expected);
        let token = "@ros2_lv/0/1/0/1/MP/%/%/n/%t/std_msgs::msg::dds_::String_/h/::,10:,:,:,,";
        assert_eq!(gid(token), gid(token));
        assert_ne!(gid(token), gid("@ros2_lv/0/1/0/2/MP"));
    }
}
