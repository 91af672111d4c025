//! A streamer's mirror of the daemon's plan, without I/O.
//!
//! Feed it every segment message ([`Mirror::on_segment`]) and, after
//! draining the segments, the newest valid heartbeat
//! ([`Mirror::on_heartbeat`]); each returns an [`Action`]: a committed
//! generation with its paths, a resync to request, or nothing to do. The
//! rules are `docs/ipc.md`, "Streaming" (resync, tail gap):
//!
//! - nothing is trusted until a `reset`, which starts the mirror afresh
//!   and names the daemon whose sequence numbers follow;
//! - every later message must carry that daemon id and the next sequence
//!   number; another daemon id (a restarted daemon), a gap or a repeat
//!   (a duplicate is no `previous + 1` either), a message that fails
//!   validation, a `generation complete` whose path count differs from
//!   the mirror's, or a `path added` whose layer height differs from the
//!   one of its generation (the other `path added` messages and the
//!   `generation complete` since the last commit or reset) clears the
//!   mirror and asks for a resync;
//! - a heartbeat counting messages the mirror never received (the tail of
//!   a burst it missed) or from another daemon does the same.
//!
//! ```
//! use vdpg_ipc::mirror::{Action, Mirror};
//! use vdpg_ipc::wire::{Point, SegmentHeader, OP_RESET, PROTOCOL_VERSION};
//! let mut m = Mirror::new();
//! let reset = SegmentHeader { protocol_version: PROTOCOL_VERSION, op: OP_RESET, sequence: 1, daemon_id: 9, ..SegmentHeader::default() };
//! assert_eq!(m.on_segment(&reset, &[]), Action::Applied);
//! assert!(m.is_synced());
//! ```

use crate::validate::{validate_segment, SegmentError};
use crate::wire::{
    Heartbeat, Point, SegmentHeader, OP_GENERATION_COMPLETE, OP_PATH_ADDED, OP_PATH_REMOVED,
    OP_RESET,
};
use std::collections::BTreeMap;
use std::fmt;

/// A path's points, as the daemon sent them.
pub type PathPoints = Vec<[f64; 3]>;

/// A committed plan generation: what a streamer writes as G-code.
#[derive(Debug, Clone, PartialEq)]
pub struct Commit {
    /// The daemon's plan generation.
    pub plan_generation: u64,
    /// The field id it was planned from.
    pub field_id: u64,
    /// The field generation it was planned from.
    pub field_generation: u64,
    /// The plan's layer height (nm) from its `generation complete` (0 from
    /// a daemon that has not planned). The streamer's emitter uses it, so
    /// its G-code equals the planner's.
    pub layer_height_nm: u32,
    /// The paths in plan order.
    pub paths: Vec<PathPoints>,
}

/// Why the mirror was cleared; its `Display` is the streamer's log line
/// (without "; resyncing").
#[derive(Debug, Clone, PartialEq)]
pub enum ResyncReason {
    /// A segment message failed validation.
    BadMessage(SegmentError),
    /// A segment from another daemon than the reset's (it restarted).
    SegmentOfAnotherDaemon,
    /// A sequence number other than the next one.
    SequenceGap {
        /// The next sequence number.
        expected: u64,
        /// The one received.
        got: u64,
    },
    /// `generation complete` with another path count than the mirror's.
    PathCount {
        /// The plan generation completed.
        plan_generation: u64,
        /// Paths the daemon's plan has.
        daemon: u64,
        /// Paths the mirror holds.
        mirror: usize,
    },
    /// A `path added` whose layer height differs from an earlier one of
    /// its generation or from the generation's `generation complete`.
    LayerHeight {
        /// The plan generation of the message that disagreed.
        plan_generation: u64,
        /// The height (nm) of the generation's earlier `path added`.
        expected: u32,
        /// The height (nm) of the message that disagreed.
        got: u32,
    },
    /// A heartbeat of another daemon (it restarted).
    HeartbeatOfAnotherDaemon,
    /// A heartbeat counting messages never received.
    TailGap {
        /// The heartbeat's last sequence number.
        sent: u64,
        /// The mirror's.
        received: u64,
    },
}

impl ResyncReason {
    /// Whether the resync request should go out at once. A bad message
    /// waits for the usual repeat interval: a peer sending garbage would
    /// otherwise make the streamer flood the daemon with requests.
    pub fn request_now(&self) -> bool {
        !matches!(self, Self::BadMessage(_))
    }
}

impl fmt::Display for ResyncReason {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::BadMessage(e) => write!(f, "bad segment message ({e})"),
            Self::SegmentOfAnotherDaemon => write!(f, "segment from another daemon (restarted)"),
            Self::SequenceGap { expected, got } => {
                write!(f, "sequence gap: expected {expected}, got {got}")
            }
            Self::PathCount {
                plan_generation,
                daemon,
                mirror,
            } => write!(
                f,
                "plan generation {plan_generation} has {daemon} paths, mirror holds {mirror}"
            ),
            Self::LayerHeight {
                plan_generation,
                expected,
                got,
            } => write!(
                f,
                "plan generation {plan_generation}: layer height {got} nm, its paths have {expected} nm"
            ),
            Self::HeartbeatOfAnotherDaemon => {
                write!(f, "heartbeat of another daemon (restarted)")
            }
            Self::TailGap { sent, received } => write!(
                f,
                "sequence gap at the tail: the daemon sent up to {sent}, received up to {received}"
            ),
        }
    }
}

/// What the streamer does after a message.
#[derive(Debug, Clone, PartialEq)]
pub enum Action {
    /// Nothing: the mirror is not synced yet and ignored the message (or
    /// the heartbeat agreed with it).
    Ignored,
    /// The message was applied (a reset, a path added or removed).
    Applied,
    /// A generation is complete: write it.
    Commit(Commit),
    /// The mirror was cleared: request a resync (see
    /// [`ResyncReason::request_now`]).
    Resync(ResyncReason),
}

/// The mirrored plan.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Mirror {
    /// Trusted: a reset was seen and no gap since.
    synced: bool,
    /// The daemon whose sequence numbers these are.
    daemon_id: u64,
    last_sequence: u64,
    /// Paths by id; ids grow in plan order, so this is the plan's order.
    paths: BTreeMap<u64, PathPoints>,
    /// Layer height (nm) of the `path added` messages since the last
    /// commit or reset (`None`: none since).
    pending_height: Option<u32>,
}

impl Mirror {
    /// An empty mirror, not synced: it waits for a reset.
    pub fn new() -> Self {
        Self::default()
    }

    /// Whether a reset was seen and nothing went missing since (else the
    /// streamer requests a resync, and repeats the request until the reset
    /// comes).
    pub fn is_synced(&self) -> bool {
        self.synced
    }

    /// The daemon of the last reset (0 before any).
    pub fn daemon_id(&self) -> u64 {
        self.daemon_id
    }

    /// The last sequence number applied.
    pub fn last_sequence(&self) -> u64 {
        self.last_sequence
    }

    /// Paths held now.
    pub fn path_count(&self) -> usize {
        self.paths.len()
    }

    fn resync(&mut self, reason: ResyncReason) -> Action {
        *self = Self::default();
        Action::Resync(reason)
    }

    /// Applies one segment message (validated here: an invalid one clears
    /// the mirror).
    pub fn on_segment(&mut self, h: &SegmentHeader, points: &[Point]) -> Action {
        if let Err(e) = validate_segment(h, points) {
            return self.resync(ResyncReason::BadMessage(e));
        }
        if h.op == OP_RESET {
            *self = Self {
                synced: true,
                daemon_id: h.daemon_id,
                last_sequence: h.sequence,
                paths: BTreeMap::new(),
                pending_height: None,
            };
            return Action::Applied;
        }
        if !self.synced {
            return Action::Ignored;
        }
        if h.daemon_id != self.daemon_id {
            return self.resync(ResyncReason::SegmentOfAnotherDaemon);
        }
        let expected = self.last_sequence.wrapping_add(1);
        if h.sequence != expected {
            return self.resync(ResyncReason::SequenceGap {
                expected,
                got: h.sequence,
            });
        }
        self.last_sequence = h.sequence;
        match h.op {
            OP_PATH_ADDED => {
                if let Some(expected) = self.pending_height {
                    if expected != h.layer_height_nm {
                        return self.resync(ResyncReason::LayerHeight {
                            plan_generation: h.plan_generation,
                            expected,
                            got: h.layer_height_nm,
                        });
                    }
                }
                self.pending_height = Some(h.layer_height_nm);
                let pts = points.iter().map(|p| [p.x, p.y, p.z]).collect();
                self.paths.insert(h.path_id, pts);
                Action::Applied
            }
            OP_PATH_REMOVED => {
                self.paths.remove(&h.path_id);
                Action::Applied
            }
            OP_GENERATION_COMPLETE => {
                if self.paths.len() as u64 != h.path_id {
                    return self.resync(ResyncReason::PathCount {
                        plan_generation: h.plan_generation,
                        daemon: h.path_id,
                        mirror: self.paths.len(),
                    });
                }
                if let Some(expected) = self.pending_height.take() {
                    if expected != h.layer_height_nm {
                        return self.resync(ResyncReason::LayerHeight {
                            plan_generation: h.plan_generation,
                            expected,
                            got: h.layer_height_nm,
                        });
                    }
                }
                Action::Commit(Commit {
                    plan_generation: h.plan_generation,
                    field_id: h.field_id,
                    field_generation: h.field_generation,
                    layer_height_nm: h.layer_height_nm,
                    paths: self.paths.values().cloned().collect(),
                })
            }
            // validate_segment admits no other operation.
            _ => Action::Applied,
        }
    }

    /// Checks the mirror against a heartbeat (validated by the caller with
    /// [`validate_heartbeat`](crate::validate::validate_heartbeat)), taken
    /// before the segment buffer was drained: the daemon sent every message
    /// it counts before it, so a mirror short of it missed some.
    pub fn on_heartbeat(&mut self, b: &Heartbeat) -> Action {
        if !self.synced {
            return Action::Ignored;
        }
        if b.daemon_id != self.daemon_id {
            return self.resync(ResyncReason::HeartbeatOfAnotherDaemon);
        }
        if b.last_sequence > self.last_sequence {
            return self.resync(ResyncReason::TailGap {
                sent: b.last_sequence,
                received: self.last_sequence,
            });
        }
        Action::Ignored
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::wire::PROTOCOL_VERSION;

    const DAEMON: u64 = 77;

    /// A daemon's segment stream: sequence numbers and path ids.
    struct Daemon {
        id: u64,
        sequence: u64,
        next_path: u64,
        plan_generation: u64,
        /// The layer height (nm) every message carries.
        layer_height_nm: u32,
    }

    impl Daemon {
        fn new(id: u64) -> Self {
            Self {
                id,
                sequence: 0,
                next_path: 1,
                plan_generation: 0,
                layer_height_nm: 606_218,
            }
        }
        fn header(&mut self, op: u32, path_id: u64) -> SegmentHeader {
            self.sequence += 1;
            SegmentHeader {
                protocol_version: PROTOCOL_VERSION,
                op,
                sequence: self.sequence,
                plan_generation: self.plan_generation,
                field_id: 1,
                field_generation: self.plan_generation,
                path_id,
                layer_height_nm: self.layer_height_nm,
                daemon_id: self.id,
                ..SegmentHeader::default()
            }
        }
        fn reset(&mut self) -> (SegmentHeader, Vec<Point>) {
            (self.header(OP_RESET, 0), vec![])
        }
        fn add(&mut self, x: f64) -> (SegmentHeader, Vec<Point>) {
            let id = self.next_path;
            self.next_path += 1;
            let pts = vec![Point { x, y: 0.0, z: 0.2 }, Point { x, y: 1.0, z: 0.2 }];
            (self.header(OP_PATH_ADDED, id), pts)
        }
        fn remove(&mut self, id: u64) -> (SegmentHeader, Vec<Point>) {
            (self.header(OP_PATH_REMOVED, id), vec![])
        }
        fn complete(&mut self, paths: u64) -> (SegmentHeader, Vec<Point>) {
            self.plan_generation += 1;
            (self.header(OP_GENERATION_COMPLETE, paths), vec![])
        }
        fn beat(&self) -> Heartbeat {
            Heartbeat {
                protocol_version: PROTOCOL_VERSION,
                daemon_id: self.id,
                last_sequence: self.sequence,
                ..Heartbeat::default()
            }
        }
    }

    fn feed(m: &mut Mirror, (h, p): (SegmentHeader, Vec<Point>)) -> Action {
        m.on_segment(&h, &p)
    }

    fn xs(c: &Commit) -> Vec<f64> {
        c.paths.iter().map(|p| p[0][0]).collect()
    }

    fn commit(a: Action) -> Commit {
        match a {
            Action::Commit(c) => c,
            other => panic!("expected a commit, got {other:?}"),
        }
    }

    #[test]
    fn generations_commit_in_order() {
        let (mut d, mut m) = (Daemon::new(DAEMON), Mirror::new());
        assert_eq!(feed(&mut m, d.reset()), Action::Applied);
        assert_eq!(feed(&mut m, d.add(1.0)), Action::Applied);
        assert_eq!(feed(&mut m, d.add(2.0)), Action::Applied);
        let c = commit(feed(&mut m, d.complete(2)));
        assert_eq!(
            (c.plan_generation, c.field_id, c.field_generation),
            (1, 1, 1)
        );
        assert_eq!(c.paths[0], [[1.0, 0.0, 0.2], [1.0, 1.0, 0.2]]);
        // A delta: path 1 goes, path 3 comes; the plan's order is the ids'.
        feed(&mut m, d.remove(1));
        feed(&mut m, d.add(3.0));
        let c = commit(feed(&mut m, d.complete(2)));
        assert_eq!((c.plan_generation, xs(&c)), (2, vec![2.0, 3.0]));
        assert_eq!(m.on_heartbeat(&d.beat()), Action::Ignored);
        assert!(m.is_synced());
        assert_eq!(
            (m.daemon_id(), m.last_sequence(), m.path_count()),
            (DAEMON, 7, 2)
        );
    }

    #[test]
    fn a_commit_carries_its_generations_layer_height() {
        let (mut d, mut m) = (Daemon::new(DAEMON), Mirror::new());
        feed(&mut m, d.reset());
        feed(&mut m, d.add(1.0));
        assert_eq!(commit(feed(&mut m, d.complete(1))).layer_height_nm, 606_218);
        // The next plan has another lattice (a whole replan): its paths and
        // its commit carry the new height.
        d.layer_height_nm = 571_000;
        feed(&mut m, d.remove(1));
        feed(&mut m, d.add(2.0));
        feed(&mut m, d.add(3.0));
        let c = commit(feed(&mut m, d.complete(2)));
        assert_eq!((c.layer_height_nm, xs(&c)), (571_000, vec![2.0, 3.0]));
        // A generation that adds nothing takes the commit's height; so
        // does a volumetric plan (0).
        d.layer_height_nm = 0;
        assert_eq!(commit(feed(&mut m, d.complete(2))).layer_height_nm, 0);
    }

    #[test]
    fn a_layer_height_that_differs_within_a_generation_resyncs() {
        let (mut d, mut m) = (Daemon::new(DAEMON), Mirror::new());
        feed(&mut m, d.reset());
        feed(&mut m, d.add(1.0));
        d.layer_height_nm = 500_000;
        let a = feed(&mut m, d.add(2.0));
        let reason = ResyncReason::LayerHeight {
            plan_generation: 0,
            expected: 606_218,
            got: 500_000,
        };
        assert_eq!(
            reason.to_string(),
            "plan generation 0: layer height 500000 nm, its paths have 606218 nm"
        );
        assert!(reason.request_now());
        assert_eq!(a, Action::Resync(reason));
        assert!(!m.is_synced());
        // The paths agree but the commit does not.
        feed(&mut m, d.reset());
        feed(&mut m, d.add(3.0));
        d.layer_height_nm = 606_218;
        let a = feed(&mut m, d.complete(1));
        assert_eq!(
            a,
            Action::Resync(ResyncReason::LayerHeight {
                plan_generation: 1,
                expected: 500_000,
                got: 606_218,
            })
        );
        // After the snapshot all agree again.
        feed(&mut m, d.reset());
        feed(&mut m, d.add(3.0));
        assert_eq!(commit(feed(&mut m, d.complete(1))).layer_height_nm, 606_218);
    }

    #[test]
    fn nothing_counts_before_the_first_reset() {
        let (mut d, mut m) = (Daemon::new(DAEMON), Mirror::new());
        assert_eq!(feed(&mut m, d.add(1.0)), Action::Ignored);
        assert_eq!(feed(&mut m, d.complete(1)), Action::Ignored);
        assert_eq!(m.on_heartbeat(&d.beat()), Action::Ignored);
        assert!(!m.is_synced());
        feed(&mut m, d.reset());
        assert!(m.is_synced());
    }

    #[test]
    fn a_lost_segment_is_a_sequence_gap() {
        let (mut d, mut m) = (Daemon::new(DAEMON), Mirror::new());
        feed(&mut m, d.reset());
        feed(&mut m, d.add(1.0));
        let _lost = d.add(2.0);
        let a = feed(&mut m, d.complete(2));
        let reason = ResyncReason::SequenceGap {
            expected: 3,
            got: 4,
        };
        assert_eq!(reason.to_string(), "sequence gap: expected 3, got 4");
        assert!(reason.request_now());
        assert_eq!(a, Action::Resync(reason));
        assert!(!m.is_synced());
        // Everything until the next reset is ignored.
        assert_eq!(feed(&mut m, d.add(3.0)), Action::Ignored);
    }

    #[test]
    fn a_duplicate_is_a_gap_too() {
        let (mut d, mut m) = (Daemon::new(DAEMON), Mirror::new());
        feed(&mut m, d.reset());
        let add = d.add(1.0);
        feed(&mut m, add.clone());
        let a = feed(&mut m, add);
        assert_eq!(
            a,
            Action::Resync(ResyncReason::SequenceGap {
                expected: 3,
                got: 2
            })
        );
        // A repeated reset is applied again: a fresh snapshot follows it.
        let reset = d.reset();
        feed(&mut m, reset.clone());
        feed(&mut m, d.add(2.0));
        assert_eq!(feed(&mut m, reset), Action::Applied);
        assert_eq!((m.path_count(), m.last_sequence()), (0, 3));
    }

    #[test]
    fn a_missed_tail_is_found_by_the_heartbeat() {
        let (mut d, mut m) = (Daemon::new(DAEMON), Mirror::new());
        feed(&mut m, d.reset());
        feed(&mut m, d.add(1.0));
        // The burst's tail never arrives; the next heartbeat counts it.
        let _ = (d.add(2.0), d.complete(2));
        let a = m.on_heartbeat(&d.beat());
        let reason = ResyncReason::TailGap {
            sent: 4,
            received: 2,
        };
        assert_eq!(
            reason.to_string(),
            "sequence gap at the tail: the daemon sent up to 4, received up to 2"
        );
        assert_eq!(a, Action::Resync(reason));
        assert!(!m.is_synced());
    }

    #[test]
    fn a_resync_restores_the_plan() {
        let (mut d, mut m) = (Daemon::new(DAEMON), Mirror::new());
        feed(&mut m, d.reset());
        feed(&mut m, d.add(1.0));
        let _lost = d.add(2.0);
        assert!(matches!(feed(&mut m, d.complete(2)), Action::Resync(_)));
        // The daemon's snapshot: reset, every current path, complete.
        feed(&mut m, d.reset());
        feed(&mut m, d.add(1.0));
        feed(&mut m, d.add(2.0));
        let c = commit(feed(&mut m, d.complete(2)));
        assert_eq!(xs(&c), [1.0, 2.0]);
        assert_eq!(m.on_heartbeat(&d.beat()), Action::Ignored);
    }

    #[test]
    fn a_new_daemon_id_resyncs() {
        let (mut d, mut m) = (Daemon::new(DAEMON), Mirror::new());
        feed(&mut m, d.reset());
        let mut restarted = Daemon::new(DAEMON + 1);
        restarted.sequence = d.sequence;
        assert_eq!(
            feed(&mut m, restarted.add(1.0)),
            Action::Resync(ResyncReason::SegmentOfAnotherDaemon)
        );
        feed(&mut m, d.reset());
        assert_eq!(
            m.on_heartbeat(&restarted.beat()),
            Action::Resync(ResyncReason::HeartbeatOfAnotherDaemon)
        );
        // The new daemon's reset is trusted.
        feed(&mut m, restarted.reset());
        assert_eq!(m.daemon_id(), DAEMON + 1);
        let c = commit(feed(&mut m, restarted.complete(0)));
        assert!(c.paths.is_empty());
    }

    #[test]
    fn inconsistent_commits_and_bad_messages_resync() {
        let (mut d, mut m) = (Daemon::new(DAEMON), Mirror::new());
        feed(&mut m, d.reset());
        feed(&mut m, d.add(1.0));
        let a = feed(&mut m, d.complete(5));
        let reason = ResyncReason::PathCount {
            plan_generation: 1,
            daemon: 5,
            mirror: 1,
        };
        assert_eq!(
            reason.to_string(),
            "plan generation 1 has 5 paths, mirror holds 1"
        );
        assert_eq!(a, Action::Resync(reason));
        feed(&mut m, d.reset());
        let (mut h, p) = d.add(1.0);
        h.protocol_version += 1;
        let a = m.on_segment(&h, &p);
        let Action::Resync(reason) = a else {
            panic!("{a:?}")
        };
        assert!(matches!(
            reason,
            ResyncReason::BadMessage(SegmentError::Version { .. })
        ));
        assert!(!reason.request_now());
        assert!(reason
            .to_string()
            .starts_with("bad segment message (protocol version"));
        assert!(!m.is_synced());
    }
}
