//! A ROS 2 node over a zenoh session, as rmw_zenoh makes one: a liveliness token for the node
//! and one for each publisher and subscription (what `ros2 node list`, `ros2 topic list` and
//! `ros2 topic info` read), publishers that are zenoh advanced publishers (a transient-local one
//! keeps its last samples for late subscribers, and announces itself so they can ask), samples
//! in CDR with rmw_zenoh's attachment, and subscriptions on the topic's exact key.

use crate::graph::{attachment, gid, EntityKind, NodeName, Qos};
use crate::msgs::{from_payload, to_payload, Message};
use std::marker::PhantomData;
use std::sync::atomic::{AtomicI64, Ordering};
use std::time::Duration;
use zenoh::liveliness::LivelinessToken;
use zenoh::Wait;
use zenoh_ext::AdvancedPublisherBuilderExt;

/// Why an entity could not be declared.
#[derive(Debug, thiserror::Error)]
pub enum NodeError {
    /// A name is not a ROS 2 name.
    #[error(transparent)]
    Name(#[from] crate::graph::NameError),
    /// zenoh refused a declaration.
    #[error("zenoh: {0}")]
    Zenoh(String),
}

fn zenoh_error(error: impl std::fmt::Display) -> NodeError {
    NodeError::Zenoh(error.to_string())
}

/// A ROS 2 node: its name in the graph and its liveliness token.
pub struct Node {
    session: zenoh::Session,
    name: NodeName,
    next_id: u32,
    _token: LivelinessToken,
}

impl Node {
    /// Node `name` in `namespace` of ROS domain `domain`, in `session`: declared at once.
    pub fn new(session: &zenoh::Session, domain: u32, namespace: &str, name: &str) -> Result<Node, NodeError> {
        let name = NodeName::new(domain, namespace, name, &session.zid().to_string())?;
        let token = session.liveliness().declare_token(name.token()).wait().map_err(zenoh_error)?;
        Ok(Node { session: session.clone(), next_id: name.id + 1, name, _token: token })
    }

    /// Where the node is in the graph.
    pub fn name(&self) -> &NodeName {
        &self.name
    }

    /// The next entity id of the node's context, and the liveliness token of an endpoint of it.
    fn endpoint<M: Message>(&mut self, kind: EntityKind, topic: &str, qos: Qos) -> (String, String) {
        let id = self.next_id;
        self.next_id += 1;
        (self.name.endpoint_token(id, kind, topic, M::TYPE, qos), self.name.data_key(topic, M::TYPE))
    }

    /// A publisher of `M` on `topic` (resolved as ROS 2 does: `~/x` private, `/x` absolute).
    pub fn publisher<M: Message>(&mut self, topic: &str, qos: Qos) -> Result<Publisher<M>, NodeError> {
        let topic = self.name.resolve(topic);
        let (token, key) = self.endpoint::<M>(EntityKind::Publisher, &topic, qos);
        let builder = self
            .session
            .declare_publisher(key)
            .reliability(if qos.reliable {
                zenoh::qos::Reliability::Reliable
            } else {
                zenoh::qos::Reliability::BestEffort
            })
            .congestion_control(zenoh::qos::CongestionControl::Drop);
        // As rmw_zenoh: a transient-local publisher keeps `depth` samples for late subscribers,
        // says it is there so that they ask it, and heartbeats its last sequence number.
        let publisher = if qos.transient_local {
            builder
                .cache(zenoh_ext::CacheConfig::default().max_samples(qos.depth as usize))
                .publisher_detection()
                .sample_miss_detection(
                    zenoh_ext::MissDetectionConfig::default().sporadic_heartbeat(Duration::from_millis(500)),
                )
                .wait()
        } else {
            builder.advanced().wait()
        }
        .map_err(zenoh_error)?;
        let liveliness = self.session.liveliness().declare_token(&token).wait().map_err(zenoh_error)?;
        Ok(Publisher {
            publisher,
            gid: gid(&token),
            seq: AtomicI64::new(0),
            topic,
            _token: liveliness,
            _message: PhantomData,
        })
    }

    /// A subscription to `M` on `topic` (resolved as for [`Node::publisher`]): each message that
    /// decodes goes to `deliver`, on zenoh's thread; one that does not is reported and dropped.
    pub fn subscription<M: Message + Send + 'static>(
        &mut self,
        topic: &str,
        qos: Qos,
        deliver: impl Fn(M) + Send + Sync + 'static,
    ) -> Result<Subscription, NodeError> {
        let topic = self.name.resolve(topic);
        let (token, key) = self.endpoint::<M>(EntityKind::Subscription, &topic, qos);
        let shown = topic.clone();
        let subscriber = self
            .session
            .declare_subscriber(key)
            .callback(move |sample| match from_payload::<M>(&sample.payload().to_bytes()) {
                Ok(message) => deliver(message),
                Err(error) => eprintln!("s2-ros: a message on {shown} that is not a {}: {error}", M::TYPE.name),
            })
            .wait()
            .map_err(zenoh_error)?;
        let liveliness = self.session.liveliness().declare_token(&token).wait().map_err(zenoh_error)?;
        Ok(Subscription { topic, _subscriber: subscriber, _token: liveliness })
    }
}

/// A publisher of `M` on one topic.
pub struct Publisher<M> {
    publisher: zenoh_ext::AdvancedPublisher<'static>,
    gid: [u8; 16],
    seq: AtomicI64,
    /// The fully qualified topic.
    pub topic: String,
    _token: LivelinessToken,
    _message: PhantomData<fn(M)>,
}

impl<M: Message> Publisher<M> {
    /// Publish `message`, numbered and stamped as rmw_zenoh stamps its samples.
    pub fn publish(&self, message: &M) -> Result<(), NodeError> {
        let seq = self.seq.fetch_add(1, Ordering::SeqCst) + 1;
        let now = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap_or_default();
        self.publisher
            .put(to_payload(message))
            .attachment(attachment(seq, now.as_nanos() as i64, &self.gid))
            .wait()
            .map_err(zenoh_error)
    }
}

/// A subscription, declared while it lives.
pub struct Subscription {
    /// The fully qualified topic.
    pub topic: String,
    _subscriber: zenoh::pubsub::Subscriber<()>,
    _token: LivelinessToken,
}
