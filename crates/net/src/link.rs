//! A publish/subscribe link: what the plant/agent protocol needs of a network, and the
//! in-memory implementation that the unit tests use. The Zenoh one ([`crate::zenoh`], feature
//! `zenoh`) is the same to the protocol.

use std::sync::mpsc::{self, Receiver, RecvTimeoutError, Sender};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use crate::keys;

/// A link that fails.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LinkError {
    #[error("the network: {0}")]
    Network(String),
    #[error("the link is closed")]
    Closed,
}

/// One address's link: it publishes to any key, and receives what is published to its inbox
/// ([`keys::inbox`]).
pub trait Link: Send {
    /// Publish `bytes` at `key`.
    fn publish(&mut self, key: &str, bytes: Vec<u8>) -> Result<(), LinkError>;
    /// The next message of the inbox, waiting up to `timeout`; `None` if none came.
    fn next(&mut self, timeout: Duration) -> Result<Option<Vec<u8>>, LinkError>;
    /// Wait, up to `timeout`, until the address's messages reach each of the agents `others`
    /// on its network of its own, if it is on one (the Zenoh link on an agents' network: their
    /// routes made); `Ok(false)` if some were not reached in time. A link with one network for
    /// everything has nothing to wait for: its hello to the plant makes the routes.
    fn reach(&mut self, others: &[String], timeout: Duration) -> Result<bool, LinkError> {
        let _ = (others, timeout);
        Ok(true)
    }
}

/// An inbox on a [`MemoryNetwork`]: (run, address, where its messages go).
type Inbox = (String, String, Sender<Vec<u8>>);

/// An in-memory network: every [`MemoryLink`] made from it (clones share it) gets the messages
/// published to its inbox, in order of publication.
#[derive(Debug, Clone, Default)]
pub struct MemoryNetwork {
    inboxes: Arc<Mutex<Vec<Inbox>>>,
}

impl MemoryNetwork {
    /// The link of address `me` in run `run`.
    pub fn link(&self, run: &str, me: &str) -> MemoryLink {
        let (tx, rx) = mpsc::channel();
        if let Ok(mut inboxes) = self.inboxes.lock() {
            inboxes.push((run.to_string(), me.to_string(), tx));
        }
        MemoryLink { network: self.clone(), rx }
    }
}

/// One address on a [`MemoryNetwork`].
#[derive(Debug)]
pub struct MemoryLink {
    network: MemoryNetwork,
    rx: Receiver<Vec<u8>>,
}

impl Link for MemoryLink {
    fn publish(&mut self, key: &str, bytes: Vec<u8>) -> Result<(), LinkError> {
        let inboxes = self.network.inboxes.lock().map_err(|_| LinkError::Closed)?;
        for (run, me, tx) in inboxes.iter() {
            if keys::in_inbox(key, run, me) {
                // A link that is gone no longer listens: like a subscriber that left.
                let _ = tx.send(bytes.clone());
            }
        }
        Ok(())
    }

    fn next(&mut self, timeout: Duration) -> Result<Option<Vec<u8>>, LinkError> {
        match self.rx.recv_timeout(timeout) {
            Ok(bytes) => Ok(Some(bytes)),
            Err(RecvTimeoutError::Timeout) => Ok(None),
            Err(RecvTimeoutError::Disconnected) => Err(LinkError::Closed),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_memory_link_gets_its_inbox_only() {
        let network = MemoryNetwork::default();
        let (mut a, mut b) = (network.link("r", "a"), network.link("r", "b"));
        let mut other_run = network.link("s", "b");
        a.publish(&keys::key("r", "b", "x"), vec![1]).unwrap();
        a.publish(&keys::key("r", "b", "y"), vec![2]).unwrap();
        let wait = Duration::from_millis(10);
        assert_eq!(b.next(wait).unwrap(), Some(vec![1]));
        assert_eq!(b.next(wait).unwrap(), Some(vec![2]));
        assert_eq!(b.next(wait).unwrap(), None);
        assert_eq!(a.next(wait).unwrap(), None);
        assert_eq!(other_run.next(wait).unwrap(), None);
    }
}
