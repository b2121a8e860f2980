//! # net
//!
//! Agents as their own programs (issue #20, docs/net.md): the plant and each agent a process
//! of its own, talking over a network.
//!
//! - [`wire`]: the versioned wire format of a message ([`wire::Envelope`]);
//! - [`clock`]: lockstep or real time, and the late and missing commands of a real-time run;
//! - [`keys`]: the key expressions, `fluidmas/<run>/<to>/<topic>`;
//! - [`link`]: the publish/subscribe [`link::Link`] the protocol needs, and an in-memory one
//!   for tests;
//! - [`transport`]: [`agents::Transport`] over a link;
//! - [`lockstep`]: the plant/agent protocol — sensors out, every command in, then the plant
//!   steps;
//! - [`process`]: the plant and agent programs on a scenario;
//! - `zenoh` (cargo feature `zenoh`): the link over Zenoh, peer to peer, TCP on given
//!   endpoints, no router. Zenoh's async runtime stays inside it; the link is sync.

pub mod clock;
pub mod keys;
pub mod link;
pub mod lockstep;
pub mod process;
pub mod transport;
pub mod wire;
#[cfg(feature = "zenoh")]
pub mod zenoh;

pub use clock::{Clock, Timeliness};
pub use link::{Link, LinkError, MemoryLink, MemoryNetwork};
pub use lockstep::{LockstepOptions, Timed};
pub use process::{ProcessError, run_agent, run_plant};
pub use transport::NetTransport;
pub use wire::{Envelope, FORMAT_VERSION};
