//! [`agents::Transport`] over a [`Link`]: what an agent process sends and receives.
//!
//! A send publishes an [`Envelope`] at `fluidmas/<run>/<to>/<topic>` stamped with the current
//! control period; a receive hands over, without waiting, what has arrived for this address
//! (a process is one address: a receive for another gets nothing). The trait stays sync: the
//! link does its waiting behind [`Link::next`].

use std::collections::VecDeque;
use std::time::Duration;

use agents::{BusError, Message, Transport};

use crate::keys;
use crate::link::{Link, LinkError};
use crate::wire::Envelope;

/// Counts of one address's traffic.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct NetStats {
    pub sent: u64,
    /// Bytes as the bus counts them (topic and payload), not the envelope's.
    pub sent_bytes: u64,
    pub received: u64,
    /// Arrivals that were not a message of this format (counted, then ignored).
    pub malformed: u64,
}

/// One address's transport over a link.
pub struct NetTransport<L: Link> {
    link: L,
    run: String,
    me: String,
    period: u64,
    round: u16,
    control_period: f64,
    arrived: VecDeque<Envelope>,
    stats: NetStats,
    /// The last error of the link (the trait's `receive` cannot return one).
    failure: Option<LinkError>,
}

impl<L: Link> NetTransport<L> {
    /// Address `me` of run `run` on `link`; periods last `control_period` seconds.
    pub fn new(link: L, run: &str, me: &str, control_period: f64) -> Self {
        NetTransport {
            link,
            run: run.to_string(),
            me: me.to_string(),
            period: 0,
            round: 0,
            control_period,
            arrived: VecDeque::new(),
            stats: NetStats::default(),
            failure: None,
        }
    }

    pub fn address(&self) -> &str {
        &self.me
    }

    /// The control period under way (its index k) and its phase (0 the decision, r + 1 the
    /// exchange round r): what a [`Transport::send`] stamps its message with.
    pub fn set_phase(&mut self, period: u64, round: u16) {
        self.period = period;
        self.round = round;
    }

    pub fn period(&self) -> u64 {
        self.period
    }

    /// The length of a control period (s).
    pub fn control_period(&self) -> f64 {
        self.control_period
    }

    /// Put `e` back: the next [`NetTransport::wait`] hands it over first.
    pub fn unread(&mut self, e: Envelope) {
        self.arrived.push_front(e);
    }

    pub fn stats(&self) -> NetStats {
        self.stats
    }

    /// Wait up to `timeout` until this address's messages reach each of `others` ([`Link::reach`]).
    pub fn reach(&mut self, others: &[String], timeout: Duration) -> Result<bool, LinkError> {
        self.link.reach(others, timeout)
    }

    /// The link's last error, if any.
    pub fn failure(&self) -> Option<&LinkError> {
        self.failure.as_ref()
    }

    /// Publish a message from this address to `to`, of period `period` and phase `round`.
    pub fn post(&mut self, to: &str, topic: &str, period: u64, round: u16, payload: Vec<u8>) -> Result<(), LinkError> {
        let size = topic.len() + payload.len();
        let (from, to_address, topic_name) = (self.me.clone(), to.to_string(), topic.to_string());
        let envelope = Envelope { from, to: to_address, topic: topic_name, period, round, payload };
        let bytes = envelope.encode().map_err(|e| LinkError::Network(e.to_string()))?;
        self.link.publish(&keys::key(&self.run, to, topic), bytes)?;
        self.stats.sent += 1;
        self.stats.sent_bytes += size as u64;
        Ok(())
    }

    /// The next envelope for this address: one that arrived before, or the next to arrive
    /// within `timeout`.
    pub fn wait(&mut self, timeout: Duration) -> Result<Option<Envelope>, LinkError> {
        if let Some(e) = self.arrived.pop_front() {
            return Ok(Some(e));
        }
        let deadline = std::time::Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(std::time::Instant::now());
            let Some(bytes) = self.link.next(left)? else { return Ok(None) };
            match Envelope::decode(&bytes) {
                Ok(e) => {
                    self.stats.received += 1;
                    return Ok(Some(e));
                }
                Err(_) => self.stats.malformed += 1,
            }
            if left.is_zero() {
                return Ok(None);
            }
        }
    }

    /// The message an envelope carries; it was sent at the start of its period.
    pub fn message(&self, e: Envelope) -> Message {
        Message {
            from: e.from,
            to: e.to,
            topic: e.topic,
            payload: e.payload,
            sent_at: e.period as f64 * self.control_period,
        }
    }
}

impl<L: Link> Transport for NetTransport<L> {
    fn send(&mut self, from: &str, to: &str, topic: &str, payload: Vec<u8>) -> Result<(), BusError> {
        if from != self.me {
            return Err(BusError::NotAllowed { from: from.into(), to: to.into(), topology: "one address per process" });
        }
        keys::check_chunk("recipient", to).map_err(|_| BusError::UnknownAddress(to.to_string()))?;
        if let Err(e) = self.post(to, topic, self.period, self.round, payload) {
            self.failure = Some(e);
        }
        Ok(())
    }

    fn receive(&mut self, to: &str) -> Vec<Message> {
        if to != self.me {
            return Vec::new();
        }
        // What arrived before first, then what is in the link now (wait hands `arrived` first).
        let mut arrived: Vec<Envelope> = self.arrived.drain(..).collect();
        loop {
            match self.wait(Duration::ZERO) {
                Ok(Some(e)) => arrived.push(e),
                Ok(None) => break,
                Err(e) => {
                    self.failure = Some(e);
                    break;
                }
            }
        }
        arrived.into_iter().map(|e| self.message(e)).collect()
    }

    fn now(&self) -> f64 {
        self.period as f64 * self.control_period
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::link::MemoryNetwork;

    #[test]
    fn messages_between_two_transports_keep_their_sender_topic_payload_and_period() {
        let network = MemoryNetwork::default();
        let mut a = NetTransport::new(network.link("r", "pump1"), "r", "pump1", 0.5);
        let mut b = NetTransport::new(network.link("r", "valve1"), "r", "valve1", 0.5);
        a.set_phase(4, 0);
        a.send("pump1", "valve1", "plan", vec![1, 2, 3]).unwrap();
        assert!(a.send("valve1", "pump1", "plan", vec![]).is_err(), "not its own address");
        std::thread::sleep(Duration::from_millis(5));
        let got = b.receive("valve1");
        assert_eq!(got.len(), 1);
        assert_eq!(
            (got[0].from.as_str(), got[0].topic.as_str(), &got[0].payload[..]),
            ("pump1", "plan", &[1u8, 2, 3][..])
        );
        assert_eq!(got[0].sent_at, 2.0);
        assert!(b.receive("pump1").is_empty(), "another address");
        assert_eq!(a.stats().sent, 1);
        assert_eq!(a.stats().sent_bytes, 4 + 3);
    }
}
