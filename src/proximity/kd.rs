//! Proximity through kiddo's k-d tree (see the module docs of `proximity`).
//! Placeholder until the kd-tree variant lands; delegates to brute force.

use super::{BruteForce, SegmentIndex, SegmentRecord};
use crate::{Real, Vec3};

/// Segment index on kiddo (work in progress: currently brute force).
#[derive(Debug, Default, Clone)]
pub struct KdIndex {
    inner: BruteForce,
}

impl SegmentIndex for KdIndex {
    fn insert(&mut self, seg: SegmentRecord) {
        self.inner.insert(seg)
    }
    fn any_within(
        &self,
        a: Vec3,
        b: Vec3,
        radius: Real,
        keep: &dyn Fn(&SegmentRecord) -> bool,
    ) -> bool {
        self.inner.any_within(a, b, radius, keep)
    }
    fn all_within(
        &self,
        a: Vec3,
        b: Vec3,
        radius: Real,
        keep: &dyn Fn(&SegmentRecord) -> bool,
        out: &mut Vec<(SegmentRecord, Real)>,
    ) {
        self.inner.all_within(a, b, radius, keep, out)
    }
    fn len(&self) -> usize {
        self.inner.len()
    }
    fn clear(&mut self) {
        self.inner.clear()
    }
}
