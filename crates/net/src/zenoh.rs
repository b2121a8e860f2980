//! The [`Link`] over Zenoh (feature `zenoh`): one Zenoh session per network a process is on,
//! TCP on the endpoints given (loopback in the tests), multicast scouting off so that two runs
//! on one machine only meet where their endpoints say. No separate broker: a session that
//! listens is a Zenoh router, and a session that only connects is a client of one (Zenoh 1.10's
//! peers do not forward between other peers).
//!
//! Two networks (docs/net.md, "Topology"):
//!
//! - the **field link**, plant ↔ agent (sensors, commands, the protocol's own messages): the
//!   plant's session is its router, each agent's field session a client of it;
//! - the **agents' network**, agent ↔ agent (the logics' proposals and plans), if the agent is
//!   given one ([`Endpoints::peers`]): a second Zenoh session, through routers of the agents' own
//!   (one per side of a cut, the routers connected to each other). Without it the agents'
//!   messages go through the plant's router.
//!
//! Each session subscribes to the address's inbox `fluidmas/<run>/<me>/*`
//! ([`crate::keys::inbox`]); what either brings lands in one queue. A publish to the plant goes
//! on the field session, one to another agent on the agents' session where there is one; a
//! publish is a Zenoh `put`. Zenoh's own runtime (tokio) does the networking on its threads;
//! this side waits on the queue.

use std::sync::mpsc::{self, Receiver, RecvTimeoutError};
use std::time::Duration;

use zenoh::Wait;
use zenoh::pubsub::Subscriber;

use crate::keys;
use crate::link::{Link, LinkError};

/// Where a session listens and whom it connects to: Zenoh endpoints such as
/// `tcp/127.0.0.1:7447`. A session that listens is a router, one that only connects a client.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Endpoints {
    pub listen: Vec<String>,
    pub connect: Vec<String>,
}

impl Endpoints {
    fn is_empty(&self) -> bool {
        self.listen.is_empty() && self.connect.is_empty()
    }
}

/// The networks of one address: the field link, and the agents' own network (`peers`; none:
/// the agents' messages take the field link).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Networks {
    pub field: Endpoints,
    pub peers: Endpoints,
}

/// How long (ms) a client keeps trying to reach its router (the plant may start after it).
const CONNECT_TIMEOUT_MS: i64 = 30_000;

/// One address's Zenoh sessions and its inbox.
pub struct ZenohLink {
    field: zenoh::Session,
    /// The agents' network's session, if the address is on one.
    peers: Option<zenoh::Session>,
    /// The inbox's subscribers, one per session (kept: dropping one undeclares it).
    _inboxes: Vec<Subscriber<()>>,
    inbox: Receiver<Vec<u8>>,
    /// On the agents' network: the token that says this address is there ([`alive`]), kept.
    _alive: Option<zenoh::liveliness::LivelinessToken>,
    run: String,
}

/// The liveliness key of address `me` of run `run` on the agents' network: its token is there
/// once its inbox's subscription is (declared after it, on the same session).
fn alive(run: &str, me: &str) -> String {
    format!("fluidmas-alive/{run}/{me}")
}

fn network<E: std::fmt::Display>(what: &str) -> impl Fn(E) -> LinkError + '_ {
    move |e| LinkError::Network(format!("zenoh, {what}: {e}"))
}

/// A session on `endpoints`: a router if it listens, else a client.
fn session(endpoints: &Endpoints) -> Result<zenoh::Session, LinkError> {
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
    zenoh::open(config).wait().map_err(network("open"))
}

impl ZenohLink {
    /// Open a session on `endpoints` and subscribe to the inbox of `me` in run `run`: one
    /// network for everything.
    pub fn open(run: &str, me: &str, endpoints: &Endpoints) -> Result<Self, LinkError> {
        Self::open_on(run, me, &Networks { field: endpoints.clone(), peers: Endpoints::default() })
    }

    /// Open a session on each of `networks` (the agents' network's only if given) and
    /// subscribe to the inbox of `me` in run `run` on each.
    pub fn open_on(run: &str, me: &str, networks: &Networks) -> Result<Self, LinkError> {
        let field = session(&networks.field)?;
        let peers = (!networks.peers.is_empty()).then(|| session(&networks.peers)).transpose()?;
        let (tx, inbox) = mpsc::channel();
        let mut inboxes = Vec::new();
        // An agent gets what is sent to every agent on the network the agents talk on.
        let to_agents = (me != keys::PLANT).then(|| (peers.as_ref().unwrap_or(&field), keys::to_agents(run)));
        let inbox_keys = std::iter::once(&field).chain(&peers).map(|s| (s, keys::inbox(run, me)));
        for (s, key) in inbox_keys.chain(to_agents) {
            let tx = tx.clone();
            let subscriber = s
                .declare_subscriber(key)
                .callback(move |sample| {
                    // The link dropped: nobody reads the queue any more.
                    let _ = tx.send(sample.payload().to_bytes().into_owned());
                })
                .wait()
                .map_err(network("subscribe"))?;
            inboxes.push(subscriber);
        }
        let token = match &peers {
            Some(p) => Some(p.liveliness().declare_token(alive(run, me)).wait().map_err(network("liveliness"))?),
            None => None,
        };
        Ok(ZenohLink { field, peers, _inboxes: inboxes, inbox, _alive: token, run: run.to_string() })
    }
}

impl Link for ZenohLink {
    fn publish(&mut self, key: &str, bytes: Vec<u8>) -> Result<(), LinkError> {
        let session = match &self.peers {
            Some(peers) if keys::recipient(key).is_some_and(|to| to != keys::PLANT) => peers,
            _ => &self.field,
        };
        session.put(key, bytes).wait().map_err(network("put"))
    }

    fn next(&mut self, timeout: Duration) -> Result<Option<Vec<u8>>, LinkError> {
        match self.inbox.recv_timeout(timeout) {
            Ok(bytes) => Ok(Some(bytes)),
            Err(RecvTimeoutError::Timeout) => Ok(None),
            Err(RecvTimeoutError::Disconnected) => Err(LinkError::Closed),
        }
    }

    fn reach(&mut self, others: &[String], timeout: Duration) -> Result<bool, LinkError> {
        let Some(peers) = &self.peers else { return Ok(true) };
        let started = std::time::Instant::now();
        let mut missing: Vec<String> = others.iter().map(|o| alive(&self.run, o)).collect();
        while !missing.is_empty() {
            if started.elapsed() >= timeout {
                return Ok(false);
            }
            let replies = peers
                .liveliness()
                .get(format!("fluidmas-alive/{}/*", self.run))
                .timeout(Duration::from_millis(500))
                .wait()
                .map_err(network("liveliness"))?;
            while let Ok(reply) = replies.recv() {
                if let Ok(sample) = reply.result() {
                    missing.retain(|m| m.as_str() != sample.key_expr().as_str());
                }
            }
            if !missing.is_empty() {
                std::thread::sleep(Duration::from_millis(100));
            }
        }
        Ok(true)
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

    /// `from` publishes `bytes` at `key` until `to` gets it (the subscriptions take a moment to
    /// propagate); what `to` got.
    fn until_heard(from: &mut ZenohLink, to: &mut ZenohLink, key: &str, bytes: Vec<u8>) -> Option<Vec<u8>> {
        for _ in 0..100 {
            from.publish(key, bytes.clone()).unwrap();
            if let Some(got) = to.next(Duration::from_millis(50)).unwrap() {
                return Some(got);
            }
        }
        None
    }

    #[test]
    fn an_agent_on_the_agents_network_reaches_the_plant_by_the_field_link_and_the_others_by_their_own_routers() {
        // Two plants' routers that know nothing of each other, and the agents' own network of
        // two routers (one per side) connected to each other: x (field: plant 1) reaches y
        // (field: plant 2) only over the agents' network, and each its own plant only.
        let (field1, field2) = (format!("tcp/127.0.0.1:{}", free_port()), format!("tcp/127.0.0.1:{}", free_port()));
        let (side_a, side_b) = (format!("tcp/127.0.0.1:{}", free_port()), format!("tcp/127.0.0.1:{}", free_port()));
        let router = |e: &str| Endpoints { listen: vec![e.to_string()], connect: vec![] };
        let mut plant1 = ZenohLink::open("n1", keys::PLANT, &router(&field1)).unwrap();
        let mut plant2 = ZenohLink::open("n1", keys::PLANT, &router(&field2)).unwrap();
        let client = |e: &str| Endpoints { listen: vec![], connect: vec![e.to_string()] };
        let x_networks = Networks { field: client(&field1), peers: router(&side_a) };
        let mut x = ZenohLink::open_on("n1", "x", &x_networks).unwrap();
        let y_peers = Endpoints { listen: vec![side_b.clone()], connect: vec![side_a.clone()] };
        let mut y = ZenohLink::open_on("n1", "y", &Networks { field: client(&field2), peers: y_peers }).unwrap();
        assert!(x.reach(&["y".to_string()], Duration::from_secs(10)).unwrap(), "y's token seen from x");
        assert!(!x.reach(&["w".to_string()], Duration::from_millis(300)).unwrap(), "no w");
        assert!(plant1.reach(&["w".to_string()], Duration::ZERO).unwrap(), "one network: nothing to wait for");
        assert_eq!(until_heard(&mut x, &mut y, &keys::key("n1", "y", "plan"), vec![1]), Some(vec![1]), "x → y");
        assert_eq!(until_heard(&mut y, &mut x, &keys::key("n1", "x", "plan"), vec![2]), Some(vec![2]), "y → x");
        let to_plant = keys::key("n1", keys::PLANT, "command");
        assert_eq!(until_heard(&mut x, &mut plant1, &to_plant, vec![3]), Some(vec![3]), "x → its plant");
        assert_eq!(plant2.next(Duration::from_millis(300)).unwrap(), None, "not the other plant's");
        assert_eq!(until_heard(&mut plant2, &mut y, &keys::key("n1", "y", "sensors"), vec![4]), Some(vec![4]));
    }
}
