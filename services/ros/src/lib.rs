//! s2gate's ROS 2 bridge: a live job as ordinary ROS 2 topics, over the zenoh that s2gate and
//! ROS 2's `rmw_zenoh` share. [`msgs`] are the messages (CDR and type hashes), [`graph`] how
//! rmw_zenoh names entities in zenoh, [`node`] a ROS 2 node over a zenoh session, and
//! [`bridge`] the live job's topics.

pub mod bridge;
pub mod graph;
pub mod msgs;
pub mod node;
