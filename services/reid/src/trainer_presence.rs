//! Whether a trainer is reachable, from its liveliness tokens.
//!
//! The liveliness subscriber's puts and deletes are not enough on their own:
//! when a router link drops and comes back, the new link's put of a trainer's
//! token can arrive before the old link's delete of the same token, and a set
//! kept from events alone then says "gone" for a trainer that is there (and
//! reid would hold its samples forever). So every delete, and every
//! `census_period` while no trainer is seen, triggers a census: a liveliness
//! query whose answer replaces the set. A trainer that appears (by event or
//! census) is reported once, so that reid asks for its weights and resends
//! what it may have missed.

use std::collections::BTreeSet;
use std::time::{Duration, Instant};

#[derive(Debug)]
pub struct TrainerPresence {
    alive: BTreeSet<String>,
    census_period: Duration,
    /// A census is wanted (a delete came, or none was taken yet).
    census_wanted: bool,
    census_at: Option<Instant>,
    /// Events that came while a census was in flight: newer than its answer.
    events_in_flight: Option<Vec<(String, bool)>>,
}

impl TrainerPresence {
    pub fn new(census_period: Duration) -> TrainerPresence {
        TrainerPresence { alive: BTreeSet::new(), census_period, census_wanted: false, census_at: None, events_in_flight: None }
    }

    /// Whether a trainer is seen now.
    pub fn reachable(&self) -> bool {
        !self.alive.is_empty()
    }

    /// A liveliness event for `token`; returns whether a trainer appeared.
    pub fn on_event(&mut self, token: &str, alive: bool) -> bool {
        if let Some(events) = self.events_in_flight.as_mut() {
            events.push((token.to_string(), alive));
        }
        if alive {
            self.alive.insert(token.to_string())
        } else {
            self.alive.remove(token);
            self.census_wanted = true;
            false
        }
    }

    /// Whether to start a census now; if so, it counts as started.
    pub fn census_due(&mut self, now: Instant) -> bool {
        if self.events_in_flight.is_some() {
            return false;
        }
        let stale = self.census_at.is_none_or(|t| now.duration_since(t) >= self.census_period);
        let due = self.census_wanted || (self.alive.is_empty() && stale);
        if due {
            self.events_in_flight = Some(Vec::new());
            self.census_wanted = false;
            self.census_at = Some(now);
        }
        due
    }

    /// The tokens a census found (`None`: the query failed, nothing changes);
    /// events that came meanwhile are newer and apply on top. Returns the
    /// trainers that appeared with it.
    pub fn on_census(&mut self, tokens: Option<BTreeSet<String>>) -> Vec<String> {
        let events = self.events_in_flight.take().unwrap_or_default();
        let Some(mut tokens) = tokens else { return vec![] };
        for (token, alive) in events {
            if alive {
                tokens.insert(token);
            } else {
                tokens.remove(&token);
            }
        }
        let appeared = tokens.difference(&self.alive).cloned().collect();
        self.alive = tokens;
        appeared
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_census_corrects_a_delete_that_came_after_the_new_put() {
        let t0 = Instant::now();
        let mut p = TrainerPresence::new(Duration::from_secs(2));
        assert!(p.census_due(t0), "the first census is taken at once");
        assert!(!p.census_due(t0), "one at a time");
        assert!(p.on_census(Some(BTreeSet::new())).is_empty());
        assert!(p.on_event("trainer/1", true), "a put: appeared");
        assert!(!p.on_event("trainer/1", true), "a repeated put is not a new trainer");
        // The link came back: its put came first, the old link's delete after.
        assert!(!p.on_event("trainer/1", false));
        assert!(!p.reachable());
        assert!(p.census_due(t0 + Duration::from_millis(100)), "a delete asks for a census");
        assert_eq!(p.on_census(Some(BTreeSet::from(["trainer/1".to_string()]))), ["trainer/1"]);
        assert!(p.reachable());
        assert!(!p.census_due(t0 + Duration::from_secs(60)), "no census while a trainer is seen and nothing was deleted");
    }

    #[test]
    fn a_census_answer_does_not_undo_newer_events() {
        let t0 = Instant::now();
        let mut p = TrainerPresence::new(Duration::from_secs(2));
        assert!(p.census_due(t0));
        // The trainer's put arrives while the census (taken before it) is on its way.
        assert!(p.on_event("trainer/1", true));
        assert!(p.on_census(Some(BTreeSet::new())).is_empty(), "not a new appearance");
        assert!(p.reachable(), "the older census does not remove it");
    }

    #[test]
    fn while_no_trainer_is_seen_a_census_is_taken_every_period() {
        let t0 = Instant::now();
        let mut p = TrainerPresence::new(Duration::from_secs(2));
        assert!(p.census_due(t0));
        p.on_census(None);
        assert!(!p.census_due(t0 + Duration::from_secs(1)));
        assert!(p.census_due(t0 + Duration::from_secs(2)));
        assert_eq!(p.on_census(Some(BTreeSet::from(["trainer/2".to_string()]))), ["trainer/2"]);
        assert!(p.reachable());
    }
}
