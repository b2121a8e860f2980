//! Key expressions: where a message is published, per run, recipient and message kind.
//!
//! `fluidmas/<run>/<to>/<topic>`: every address (an agent's component id, or [`PLANT`])
//! subscribes to `fluidmas/<run>/<itself>/*`, so it gets what is sent to it and nothing else,
//! and two runs on one network (a run id each) never see each other's messages.

/// The plant's address.
pub const PLANT: &str = "_plant";

/// Every agent's address: what is published to it reaches every agent (not the plant), e.g. an
/// exchange round's batch of one agent, from which each takes the messages to itself.
pub const AGENTS: &str = "_agents";

/// A name that cannot be one chunk of a key expression: empty, or with `/`, `*`, `$`, `?`, `#`
/// or whitespace.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("'{name}' cannot be part of a key expression (a {what} must be non-empty, without / * $ ? # or spaces)")]
pub struct KeyError {
    pub what: &'static str,
    pub name: String,
}

/// Check that `name` is one chunk of a key expression.
pub fn check_chunk(what: &'static str, name: &str) -> Result<(), KeyError> {
    let bad = |c: char| matches!(c, '/' | '*' | '$' | '?' | '#') || c.is_whitespace();
    if name.is_empty() || name.chars().any(bad) {
        return Err(KeyError { what, name: name.to_string() });
    }
    Ok(())
}

/// Where a message of kind `topic` for `to` is published in run `run`.
pub fn key(run: &str, to: &str, topic: &str) -> String {
    format!("fluidmas/{run}/{to}/{topic}")
}

/// What address `me` subscribes to in run `run`.
pub fn inbox(run: &str, me: &str) -> String {
    format!("fluidmas/{run}/{me}/*")
}

/// The recipient of a message published at `key` (its third chunk), if it is one of ours.
pub fn recipient(key: &str) -> Option<&str> {
    key.strip_prefix("fluidmas/")?.split('/').nth(1)
}

/// What every agent subscribes to in run `run`, besides its inbox: what is sent to [`AGENTS`].
pub fn to_agents(run: &str) -> String {
    inbox(run, AGENTS)
}

/// Whether `key` is for `me` in run `run`: in its inbox, or (an agent's) sent to [`AGENTS`] (the
/// in-memory link's matching; Zenoh matches the same way).
pub fn in_inbox(key: &str, run: &str, me: &str) -> bool {
    let of = |to: &str| {
        key.strip_prefix(&format!("fluidmas/{run}/{to}/"))
            .is_some_and(|topic| !topic.is_empty() && !topic.contains('/'))
    };
    of(me) || (me != PLANT && of(AGENTS))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_address_gets_its_own_messages_only() {
        let k = key("r1", "pump1", "sensors");
        assert_eq!(k, "fluidmas/r1/pump1/sensors");
        assert!(in_inbox(&k, "r1", "pump1"));
        assert!(!in_inbox(&k, "r2", "pump1"), "another run");
        assert!(!in_inbox(&k, "r1", "pump10"), "another agent");
        assert!(!in_inbox("fluidmas/r1/pump1/a/b", "r1", "pump1"), "one chunk of topic");
        assert_eq!(recipient(&k), Some("pump1"));
        assert_eq!(recipient("other/r1/pump1/x"), None);
        assert_eq!(inbox("r1", PLANT), "fluidmas/r1/_plant/*");
        let all = key("r1", AGENTS, "batch");
        assert!(in_inbox(&all, "r1", "pump1") && !in_inbox(&all, "r1", PLANT), "every agent's, not the plant's");
        assert_eq!(to_agents("r1"), "fluidmas/r1/_agents/*");
        assert!(check_chunk("run id", "run-42").is_ok());
        for bad in ["", "a/b", "a*", "$x", "a b"] {
            assert!(check_chunk("component id", bad).is_err(), "{bad:?}");
        }
    }
}
