//! The daemon's side of the segment stream, as pure state: the daemon id,
//! the sequence numbers, the run of failed sends and the heartbeat
//! counter. No I/O here — `vdpg serve` asks for the next header, sends it
//! (`transport::send_slice`), tells the sender whether that worked and
//! logs what [`SegmentSender::record`] reports.
//!
//! A failed send (backpressure timeout) still uses up its sequence number,
//! so a streamer sees the gap and resyncs; failures are reported once per
//! run (a stuck streamer fails every message until it drains or dies) and
//! the run's length when a send succeeds again.
//!
//! ```
//! use vdpg_ipc::sender::{Delivery, PlanRef, SegmentSender};
//! use vdpg_ipc::wire::OP_RESET;
//! let mut s = SegmentSender::new(42);
//! let h = s.next_segment(OP_RESET, 0, 0, PlanRef::default());
//! assert_eq!((h.sequence, h.daemon_id), (1, 42));
//! assert_eq!(s.record(false), Delivery::FirstLost { sequence: 1 });
//! s.next_segment(OP_RESET, 0, 0, PlanRef::default());
//! assert_eq!(s.record(true), Delivery::Recovered { lost: 1 });
//! assert_eq!(s.heartbeat(0).last_sequence, 2);
//! ```

use crate::wire::{Heartbeat, SegmentHeader, PROTOCOL_VERSION};

/// What the segment messages are about: the plan generation, the field
/// generation it answers and the plan's layer height (all 0 before the
/// first plan / field). Every header built from one `PlanRef` carries the
/// same layer height, so all messages of a generation agree on it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct PlanRef {
    /// [`SegmentHeader::plan_generation`].
    pub plan_generation: u64,
    /// [`SegmentHeader::field_id`].
    pub field_id: u64,
    /// [`SegmentHeader::field_generation`].
    pub field_generation: u64,
    /// [`SegmentHeader::layer_height_nm`]: the plan's layer height (nm),
    /// 0 before any plan.
    pub layer_height_nm: u32,
}

/// What one send's result means for the log ([`SegmentSender::record`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Delivery {
    /// Delivered, as were the messages before it.
    Delivered,
    /// Delivered after `lost` messages that were not (now reset to 0).
    Recovered {
        /// Failed sends in the run that ended.
        lost: u64,
    },
    /// Not delivered, the first of a run: worth a log line.
    FirstLost {
        /// Its sequence number.
        sequence: u64,
    },
    /// Not delivered, in a run already reported.
    StillLost,
}

/// The daemon's segment-stream counters.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SegmentSender {
    daemon_id: u64,
    sequence: u64,
    lost: u64,
    beats: u64,
}

impl SegmentSender {
    /// A fresh stream of the daemon `daemon_id` (random, chosen at its
    /// start, never 0: it tells streamers which daemon's sequence numbers
    /// they hold). Nothing sent yet.
    pub fn new(daemon_id: u64) -> Self {
        Self {
            daemon_id,
            sequence: 0,
            lost: 0,
            beats: 0,
        }
    }

    /// The daemon id in every header.
    pub fn daemon_id(&self) -> u64 {
        self.daemon_id
    }

    /// Sequence number of the last segment message (0: none yet).
    pub fn sequence(&self) -> u64 {
        self.sequence
    }

    /// Sends failed since the last success.
    pub fn lost(&self) -> u64 {
        self.lost
    }

    /// Heartbeats handed out so far.
    pub fn beats(&self) -> u64 {
        self.beats
    }

    /// The header of the next segment message: the next sequence number
    /// (used up whether or not the send then succeeds), and the plan
    /// generation, field and layer height of `plan`.
    pub fn next_segment(
        &mut self,
        op: u32,
        path_id: u64,
        layer: u32,
        plan: PlanRef,
    ) -> SegmentHeader {
        self.sequence += 1;
        SegmentHeader {
            protocol_version: PROTOCOL_VERSION,
            op,
            sequence: self.sequence,
            plan_generation: plan.plan_generation,
            field_id: plan.field_id,
            field_generation: plan.field_generation,
            path_id,
            layer,
            layer_height_nm: plan.layer_height_nm,
            daemon_id: self.daemon_id,
        }
    }

    /// Records whether the message of [`Self::next_segment`] reached every
    /// streamer, and says what to log.
    pub fn record(&mut self, delivered: bool) -> Delivery {
        match (delivered, self.lost) {
            (true, 0) => Delivery::Delivered,
            (true, lost) => {
                self.lost = 0;
                Delivery::Recovered { lost }
            }
            (false, lost) => {
                self.lost += 1;
                if lost == 0 {
                    Delivery::FirstLost {
                        sequence: self.sequence,
                    }
                } else {
                    Delivery::StillLost
                }
            }
        }
    }

    /// The next heartbeat: the last sequence number handed out, the plan
    /// generation and the beat counter (from 1).
    pub fn heartbeat(&mut self, plan_generation: u64) -> Heartbeat {
        self.beats += 1;
        Heartbeat {
            protocol_version: PROTOCOL_VERSION,
            reserved: 0,
            daemon_id: self.daemon_id,
            last_sequence: self.sequence,
            plan_generation,
            beat: self.beats,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::validate::{validate_heartbeat, validate_segment};
    use crate::wire::{Point, OP_GENERATION_COMPLETE, OP_PATH_ADDED, OP_PATH_REMOVED};

    const PLAN: PlanRef = PlanRef {
        plan_generation: 3,
        field_id: 7,
        field_generation: 12,
        layer_height_nm: 606_218,
    };

    #[test]
    fn sequence_numbers_start_at_1_and_increase_by_one_per_message() {
        let mut s = SegmentSender::new(99);
        assert_eq!(s.sequence(), 0);
        let points = [
            Point::default(),
            Point {
                x: 1.0,
                ..Point::default()
            },
        ];
        let added = s.next_segment(OP_PATH_ADDED, 5, 2, PLAN);
        assert_eq!(
            added,
            SegmentHeader {
                protocol_version: PROTOCOL_VERSION,
                op: OP_PATH_ADDED,
                sequence: 1,
                plan_generation: 3,
                field_id: 7,
                field_generation: 12,
                path_id: 5,
                layer: 2,
                layer_height_nm: 606_218,
                daemon_id: 99,
            }
        );
        validate_segment(&added, &points).expect("a valid header");
        // A failed send uses its number up all the same.
        s.record(false);
        let removed = s.next_segment(OP_PATH_REMOVED, 5, 0, PLAN);
        let done = s.next_segment(OP_GENERATION_COMPLETE, 0, 0, PlanRef::default());
        assert_eq!((removed.sequence, done.sequence), (2, 3));
        assert_eq!(
            (done.field_id, done.plan_generation, done.layer_height_nm),
            (0, 0, 0)
        );
        validate_segment(&removed, &[]).expect("a valid header");
        assert_eq!(s.sequence(), 3);
        assert_eq!(s.daemon_id(), 99);
    }

    /// Every message of one generation carries its plan's layer height,
    /// and the next generation's messages carry the next plan's.
    #[test]
    fn every_message_of_a_generation_carries_its_layer_height() {
        let mut s = SegmentSender::new(8);
        let first = PlanRef {
            layer_height_nm: 500_000,
            ..PLAN
        };
        let second = PlanRef {
            plan_generation: 4,
            layer_height_nm: 571_000,
            ..PLAN
        };
        let points = [
            Point::default(),
            Point {
                y: 1.0,
                ..Point::default()
            },
        ];
        let burst = |s: &mut SegmentSender, plan| {
            [
                s.next_segment(OP_PATH_REMOVED, 1, 0, plan),
                s.next_segment(OP_PATH_ADDED, 2, 0, plan),
                s.next_segment(OP_PATH_ADDED, 3, 1, plan),
                s.next_segment(OP_GENERATION_COMPLETE, 2, 0, plan),
            ]
        };
        for h in burst(&mut s, first) {
            assert_eq!((h.plan_generation, h.layer_height_nm), (3, 500_000));
        }
        for h in burst(&mut s, second) {
            assert_eq!((h.plan_generation, h.layer_height_nm), (4, 571_000));
            let payload: &[Point] = if h.op == OP_PATH_ADDED { &points } else { &[] };
            validate_segment(&h, payload).expect("a valid header");
        }
        // Height 0 (no plan yet) is carried as any other.
        let h = s.next_segment(
            OP_PATH_ADDED,
            4,
            0,
            PlanRef {
                layer_height_nm: 0,
                ..PLAN
            },
        );
        assert_eq!(h.layer_height_nm, 0);
        assert_eq!(s.sequence(), 9);
    }

    #[test]
    fn failures_are_reported_once_per_run_and_counted_until_a_success() {
        let mut s = SegmentSender::new(1);
        s.next_segment(OP_PATH_REMOVED, 1, 0, PLAN);
        assert_eq!(s.record(true), Delivery::Delivered);
        s.next_segment(OP_PATH_REMOVED, 2, 0, PLAN);
        assert_eq!(s.record(false), Delivery::FirstLost { sequence: 2 });
        for _ in 0..3 {
            s.next_segment(OP_PATH_REMOVED, 2, 0, PLAN);
            assert_eq!(s.record(false), Delivery::StillLost);
        }
        assert_eq!(s.lost(), 4);
        s.next_segment(OP_PATH_REMOVED, 3, 0, PLAN);
        assert_eq!(s.record(true), Delivery::Recovered { lost: 4 });
        assert_eq!(s.lost(), 0);
        assert_eq!(s.record(true), Delivery::Delivered);
        // A new run is reported again, with its own first number.
        s.next_segment(OP_PATH_REMOVED, 4, 0, PLAN);
        assert_eq!(s.record(false), Delivery::FirstLost { sequence: 7 });
    }

    #[test]
    fn heartbeats_carry_the_last_sequence_and_count_from_1() {
        let mut s = SegmentSender::new(5);
        let b = s.heartbeat(0);
        assert_eq!(
            b,
            Heartbeat {
                protocol_version: PROTOCOL_VERSION,
                reserved: 0,
                daemon_id: 5,
                last_sequence: 0,
                plan_generation: 0,
                beat: 1,
            }
        );
        validate_heartbeat(&b).expect("a valid heartbeat");
        s.next_segment(OP_PATH_REMOVED, 1, 0, PLAN);
        s.next_segment(OP_PATH_REMOVED, 2, 0, PLAN);
        let b = s.heartbeat(3);
        assert_eq!((b.last_sequence, b.plan_generation, b.beat), (2, 3, 2));
        assert_eq!(s.beats(), 2);
    }
}
