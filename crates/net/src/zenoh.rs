//! The [`Link`] over Zenoh (feature `zenoh`): one Zenoh session per process, TCP on the
//! endpoints given (loopback in the tests), multicast scouting off so that two runs on one
//! machine only meet where their endpoints say. No separate broker: the session that listens
//! (the plant's) is a Zenoh router, and the sessions that connect to it (the agents') are its
//! clients, so that agents connected to the plant alone reach each other through it (Zenoh
//! 1.10's peers do not forward between other peers). The address subscribes to its inbox
//! `fluidmas/<run>/<me>/*` ([`crate::keys::inbox`]); a publish is a Zenoh `put`. Zenoh's own
//! runtime (tokio) does the networking on its threads; this side waits with Zenoh's
//! synchronous `wait()` and the subscriber's FIFO channel.

use std::time::Duration;

use zenoh::Wait;
use zenoh::handlers::FifoChannelHandler;
use zenoh::pubsub::Subscriber;
use zenoh::sample::Sample;

use crate::keys;
use crate::link::{Link, LinkError};

/// Where a session listens and whom it connects to: Zenoh endpoints such as
/// `tcp/127.0.0.1:7447`. A session that listens is a router, one that only connects a client.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Endpoints {
    pub listen: Vec<String>,
    pub connect: Vec<String>,
}

/// How long (ms) a client keeps trying to reach its router (the plant may start after it).
const CONNECT_TIMEOUT_MS: i64 = 30_000;

/// One address's Zenoh session and its inbox.
pub struct ZenohLink {
    session: zenoh::Session,
    inbox: Subscriber<FifoChannelHandler<Sample>>,
}

fn network<E: std::fmt::Display>(what: &str) -> impl Fn(E) -> LinkError + '_ {
    move |e| LinkError::Network(format!("zenoh, {what}: {e}"))
}

impl ZenohLink {
    /// Open a session on `endpoints` and subscribe to the inbox of `me` in run `run`.
    pub fn open(run: &str, me: &str, endpoints: &Endpoints) -> Result<Self, LinkError> {
        let mut config = zenoh::Config::default();
        let list = |v: &[String]| format!("[{}]", v.iter().map(|e| format!("{e:?}")).collect::<Vec<_>>().join(","));
        for (key, value) in [
            ("mode", if endpoints.listen.is_empty() { "\"client\"" } else { "\"router\"" }.to_string()),
            ("scouting/multicast/enabled", "false".to_string()),
            ("listen/endpoints", list(&endpoints.listen)),
            ("connect/endpoints", list(&endpoints.connect)),
            // A client started before its router keeps trying for this long (ms), then fails.
            ("connect/timeout_ms", CONNECT_TIMEOUT_MS.to_string()),
        ] {
            config.insert_json5(key, &value).map_err(network(key))?;
        }
        let session = zenoh::open(config).wait().map_err(network("open"))?;
        let inbox = session.declare_subscriber(keys::inbox(run, me)).wait().map_err(network("subscribe"))?;
        Ok(ZenohLink { session, inbox })
    }
}

impl Link for ZenohLink {
    fn publish(&mut self, key: &str, bytes: Vec<u8>) -> Result<(), LinkError> {
        self.session.put(key, bytes).wait().map_err(network("put"))
    }

    fn next(&mut self, timeout: Duration) -> Result<Option<Vec<u8>>, LinkError> {
        let sample = self.inbox.recv_timeout(timeout).map_err(|_| LinkError::Closed)?;
        Ok(sample.map(|s| s.payload().to_bytes().into_owned()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A free TCP port on the loopback (the OS's choice).
    fn free_port() -> u16 {
        std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
    }

    #[test]
    fn a_router_and_its_clients_on_the_loopback_carry_a_message_and_another_run_sees_nothing() {
        let endpoint = format!("tcp/127.0.0.1:{}", free_port());
        let listen = Endpoints { listen: vec![endpoint.clone()], connect: vec![] };
        let connect = Endpoints { listen: vec![], connect: vec![endpoint] };
        let mut a = ZenohLink::open("z1", "a", &listen).unwrap();
        let mut b = ZenohLink::open("z1", "b", &connect).unwrap();
        let mut other = ZenohLink::open("z2", "b", &connect).unwrap();
        // b says hello until a hears it (the subscriptions take a moment to propagate).
        let mut heard = None;
        for _ in 0..100 {
            b.publish(&keys::key("z1", "a", "hello"), vec![7]).unwrap();
            heard = a.next(Duration::from_millis(50)).unwrap();
            if heard.is_some() {
                break;
            }
        }
        assert_eq!(heard, Some(vec![7]));
        a.publish(&keys::key("z1", "b", "x"), vec![1, 2]).unwrap();
        assert_eq!(b.next(Duration::from_secs(5)).unwrap(), Some(vec![1, 2]));
        assert_eq!(other.next(Duration::from_millis(200)).unwrap(), None, "another run id");
        // Two clients of the router reach each other through it.
        let mut c = ZenohLink::open("z1", "c", &connect).unwrap();
        let mut heard = None;
        for _ in 0..100 {
            c.publish(&keys::key("z1", "b", "x"), vec![3]).unwrap();
            heard = b.next(Duration::from_millis(50)).unwrap();
            if heard.is_some() {
                break;
            }
        }
        assert_eq!(heard, Some(vec![3]), "c → a → b");
    }
}
