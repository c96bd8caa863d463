//! What every node (the world's, each agent's) is fed and hands back: the shared vocabulary of
//! the sans-I/O state machines and the drivers or in-process networks that run them.

use crate::keys::Topic;
use crate::wire::Body;

/// What a node is told.
#[derive(Clone, Debug)]
pub enum Input<'a> {
    /// `payload` arrived on `key`: the node parses the key, decodes and validates the bytes.
    Message { key: &'a str, payload: &'a [u8] },
    /// A liveliness token under `alive/**` appeared (`up`) or vanished.
    Liveliness { key: &'a str, up: bool },
    /// A message from an in-process network whose peers are our own nodes (the simulator):
    /// already typed, so it is not decoded again.
    Typed { topic: Topic, body: Body },
    /// The driver dropped `n` arrivals before they reached the node, for `reason` (a payload
    /// over the size limit, not even copied; a full queue): the node counts them with its own.
    Dropped { reason: &'static str, n: u64 },
}

/// Something a node wants published.
#[derive(Clone, Debug, PartialEq)]
pub struct Transmit {
    pub topic: Topic,
    pub body: Body,
}
