//! The whole dynamic state of a world as bytes, so another process can mirror it exactly: a runtime
//! publishes snapshots and agent processes plan on their restored copies.
//!
//! Layout (little endian): magic `TWS2`, body count, worker count, covered words, coarse cells, then every
//! field in a fixed order. [`World::restore_snapshot`] checks the shape against its own map and the values
//! for what a world can hold (finite numbers, a real station to be docked on, coverage counts that agree
//! with the coverage bits), and rejects anything else with an error, leaving the world unchanged.
//!
//! A mirror that follows one world step by step (an agent process, the live recorder) is usually one step
//! behind the snapshot it restores. Then the coverage bits, most of the bytes, are not read: the world covers
//! the discs of the workers the snapshot credits with new points, as the step did, and keeps the result only
//! if it matches the snapshot's per-worker credits, covered count and coverage digest (a 64-bit fingerprint
//! of the covered set); otherwise it restores the whole snapshot as any other. Version 2 (`TWS2`) added the
//! digest.

use glam::Vec2;

use crate::world::World;

const MAGIC: u32 = u32::from_le_bytes(*b"TWS2");
/// The first layout, without the coverage digest: refused with a message saying so.
const MAGIC_V1: u32 = u32::from_le_bytes(*b"TWS1");

/// Why a snapshot could not be restored.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum SnapshotError {
    #[error("snapshot is {got} bytes, expected {expected} for this scenario")]
    Length { got: usize, expected: usize },
    #[error("not a world snapshot (bad magic)")]
    Magic,
    #[error(
        "a snapshot of the first layout (TWS1, without the coverage digest); this build reads TWS2"
    )]
    OldLayout,
    #[error("snapshot of another scenario shape: {0}")]
    Shape(&'static str),
    #[error("snapshot holds an impossible state: {0}")]
    Value(&'static str),
}

/// How [`World::restore_snapshot`] restored a snapshot.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Restored {
    /// Every field read and checked.
    Full,
    /// The snapshot of the step after this world's: its coverage derived from this world's, not read.
    NextStep,
}

struct Writer<'a> {
    out: &'a mut [u8],
    at: usize,
}

impl Writer<'_> {
    fn put(&mut self, bytes: &[u8]) {
        self.out[self.at..self.at + bytes.len()].copy_from_slice(bytes);
        self.at += bytes.len();
    }
    fn u32(&mut self, v: u32) {
        self.put(&v.to_le_bytes());
    }
    fn u64(&mut self, v: u64) {
        self.put(&v.to_le_bytes());
    }
    fn f32(&mut self, v: f32) {
        self.put(&v.to_le_bytes());
    }
    /// A whole array in one pass over one slice (a plain copy on little-endian machines): the coverage
    /// bits are most of a snapshot's bytes.
    fn u64s(&mut self, values: &[u64]) {
        let out = &mut self.out[self.at..self.at + values.len() * 8];
        for (chunk, v) in out.chunks_exact_mut(8).zip(values) {
            chunk.copy_from_slice(&v.to_le_bytes());
        }
        self.at += values.len() * 8;
    }
    fn u32s(&mut self, values: &[u32]) {
        let out = &mut self.out[self.at..self.at + values.len() * 4];
        for (chunk, v) in out.chunks_exact_mut(4).zip(values) {
            chunk.copy_from_slice(&v.to_le_bytes());
        }
        self.at += values.len() * 4;
    }
}

struct Reader<'a> {
    bytes: &'a [u8],
    at: usize,
}

impl Reader<'_> {
    fn take<const N: usize>(&mut self) -> [u8; N] {
        let mut b = [0u8; N];
        b.copy_from_slice(&self.bytes[self.at..self.at + N]);
        self.at += N;
        b
    }
    fn u32(&mut self) -> u32 {
        u32::from_le_bytes(self.take())
    }
    fn u64(&mut self) -> u64 {
        u64::from_le_bytes(self.take())
    }
    fn f32(&mut self) -> f32 {
        f32::from_le_bytes(self.take())
    }
    /// The next `n` little-endian `u64`s, read in one pass (see [`Writer::u64s`]).
    fn u64s(&mut self, n: usize) -> impl Iterator<Item = u64> + use<'_> {
        let bytes = &self.bytes[self.at..self.at + n * 8];
        self.at += n * 8;
        bytes
            .chunks_exact(8)
            .map(|c| u64::from_le_bytes(c.try_into().expect("8 bytes")))
    }
    fn u32s(&mut self, n: usize) -> impl Iterator<Item = u32> + use<'_> {
        let bytes = &self.bytes[self.at..self.at + n * 4];
        self.at += n * 4;
        bytes
            .chunks_exact(4)
            .map(|c| u32::from_le_bytes(c.try_into().expect("4 bytes")))
    }
}

/// Byte lengths of a snapshot's fixed-size parts.
const HEADER_LEN: usize = 5 * 4;
/// Position (2), heading, linear and angular velocity.
const BODY_LEN: usize = 5 * 4;
/// Energy, docked, dock offset (2), recharges, coverage credit.
const WORKER_LEN: usize = 4 + 1 + 8 + 4 + 4;
/// Where a worker's coverage credit is in its block.
const CREDIT_AT: usize = 4 + 1 + 8 + 4;
/// Total collisions, steps, terminated, truncated, seed, rng word position, stream.
const TAIL_LEN: usize = 8 + 4 + 1 + 1 + 8 + 16 + 8;

/// Where each part of a snapshot starts, for one world's shape.
/// Reads the steps count of a snapshot of one world's shape without the world (a live recorder's reader
/// thread uses it to copy only the states it draws): [`World::snapshot_step_reader`].
#[derive(Clone, Copy, Debug)]
pub struct StepReader {
    len: usize,
    at: usize,
}

impl StepReader {
    /// The steps count of `bytes`, if they are a snapshot of the world's length and layout version.
    pub fn steps(&self, bytes: &[u8]) -> Option<u32> {
        if bytes.len() != self.len || bytes[..4] != MAGIC.to_le_bytes() {
            return None;
        }
        Some(u32::from_le_bytes(
            bytes[self.at..self.at + 4].try_into().ok()?,
        ))
    }
}

struct Layout {
    bodies: usize,
    workers: usize,
    words: usize,
    covered_count: usize,
    digest: usize,
    collisions: usize,
    /// Where the steps count is (after the total collisions).
    steps: usize,
    len: usize,
}

impl World {
    fn snapshot_layout(&self) -> Layout {
        let bodies = HEADER_LEN;
        let workers = bodies + self.body_count() * BODY_LEN;
        let words = workers + self.worker_count() * WORKER_LEN + self.interferer_count() * 4;
        let covered_count = words + self.covered.words.len() * 8;
        let digest = covered_count + 8 + self.comm_uncovered.len() * 4;
        let collisions = digest + 8;
        let len = collisions + self.agent_count() * 4 + TAIL_LEN;
        Layout {
            bodies,
            workers,
            words,
            covered_count,
            digest,
            collisions,
            steps: len - TAIL_LEN + 8,
            len,
        }
    }

    /// Bytes of a snapshot of this world.
    pub fn snapshot_len(&self) -> usize {
        self.snapshot_layout().len
    }

    /// Writes the snapshot into `out` (length [`World::snapshot_len`]). Allocation-free.
    pub fn write_snapshot(&self, out: &mut [u8]) {
        assert_eq!(out.len(), self.snapshot_len(), "snapshot buffer length");
        let mut w = Writer { out, at: 0 };
        w.u32(MAGIC);
        w.u32(self.body_count() as u32);
        w.u32(self.worker_count() as u32);
        w.u32(self.covered.words.len() as u32);
        w.u32(self.comm_uncovered.len() as u32);
        for b in 0..self.body_count() {
            w.f32(self.pos[b][0]);
            w.f32(self.pos[b][1]);
            w.f32(self.heading[b]);
            w.f32(self.linear[b]);
            w.f32(self.angular[b]);
        }
        for i in 0..self.worker_count() {
            w.f32(self.energy[i]);
            w.put(&[self.docked[i]]);
            w.f32(self.dock_offset[i][0]);
            w.f32(self.dock_offset[i][1]);
            w.u32(self.recharges[i]);
            w.u32(self.coverage_credit[i]);
        }
        for &t in &self.turn_timer {
            w.f32(t);
        }
        w.u64s(&self.covered.words);
        w.u64(self.covered_count);
        w.u32s(&self.comm_uncovered);
        w.u64(self.coverage_digest);
        w.u32s(&self.collisions);
        w.u64(self.total_collisions);
        w.u32(self.steps);
        w.put(&[self.terminated as u8, self.truncated as u8]);
        w.u64(self.seed);
        w.put(&self.rng.get_word_pos().to_le_bytes());
        w.u64(self.rng.get_stream());
        assert_eq!(w.at, w.out.len());
    }

    /// Checks the values of a snapshot of the right length and shape (see [`World::restore_snapshot`]).
    /// Snapshots come from other processes: one that no world could produce must not reach the step code
    /// (fuzzing found one whose coarse uncovered counts disagreed with its coverage bits, and a step
    /// underflowed a counter).
    fn check_snapshot_values(&self, bytes: &[u8]) -> Result<(), SnapshotError> {
        self.check_motion_values(bytes)?;
        self.check_coverage_values(bytes)
    }

    /// The bodies', workers' and interferers' values: finite, inside the area's bounding box, docked on a
    /// station that exists.
    fn check_motion_values(&self, bytes: &[u8]) -> Result<(), SnapshotError> {
        let mut r = Reader {
            bytes,
            at: HEADER_LEN,
        };
        let finite = |v: f32, what| {
            if v.is_finite() {
                Ok(())
            } else {
                Err(SnapshotError::Value(what))
            }
        };
        let raster = &self.map().raster;
        let (lo, hi) = (
            raster.origin,
            raster.origin + Vec2::new(raster.cols as f32, raster.rows as f32) * raster.resolution,
        );
        for _ in 0..self.body_count() {
            let p = Vec2::new(r.f32(), r.f32());
            for _ in 0..3 {
                finite(r.f32(), "a body's heading or velocity is not finite")?;
            }
            if !p.is_finite() {
                return Err(SnapshotError::Value("a body's position is not finite"));
            }
            if !(p.cmpge(lo).all() && p.cmple(hi).all()) {
                return Err(SnapshotError::Value(
                    "a body is outside the area's bounding box",
                ));
            }
        }
        let stations = self.station_count();
        for _ in 0..self.worker_count() {
            finite(r.f32(), "a worker's energy is not finite")?;
            let docked = r.take::<1>()[0];
            if docked != u8::MAX && docked as usize >= stations {
                return Err(SnapshotError::Value(
                    "a worker is docked on a station that does not exist",
                ));
            }
            finite(r.f32(), "a dock offset is not finite")?;
            finite(r.f32(), "a dock offset is not finite")?;
            r.take::<8>();
        }
        for _ in 0..self.interferer_count() {
            finite(r.f32(), "an interferer's turn timer is not finite")?;
        }
        Ok(())
    }

    /// The coverage bits and counts: only coverable points covered, and the covered count and the coarse
    /// uncovered counts agree with the bits.
    fn check_coverage_values(&self, bytes: &[u8]) -> Result<(), SnapshotError> {
        let map = self.map();
        let mut r = Reader {
            bytes,
            at: self.snapshot_layout().words,
        };
        // One branch-free pass over the coverage bits, checked once at the end.
        let (mut covered, mut outside) = (0u64, 0u64);
        for (word, &coverable) in r.u64s(map.coverable.words.len()).zip(&map.coverable.words) {
            outside |= word & !coverable;
            covered += u64::from(word.count_ones());
        }
        if outside != 0 {
            return Err(SnapshotError::Value(
                "a point outside the coverable area is covered",
            ));
        }
        if r.u64() != covered {
            return Err(SnapshotError::Value(
                "the covered count disagrees with the coverage bits",
            ));
        }
        let (mut uncovered, mut too_many) = (0u64, false);
        for (c, &coverable) in r.u32s(map.comm_coverable.len()).zip(&map.comm_coverable) {
            too_many |= c > coverable;
            uncovered += u64::from(c);
        }
        if too_many {
            return Err(SnapshotError::Value(
                "a coarse cell has more uncovered points than points",
            ));
        }
        if uncovered != map.coverable_count - covered {
            return Err(SnapshotError::Value(
                "the coarse uncovered counts disagree with the coverage bits",
            ));
        }
        Ok(())
    }

    /// The step count a snapshot of this scenario holds, read without restoring it (a viewer that draws
    /// every few steps looks at each state's count first); `None` for bytes of another length or magic.
    pub fn snapshot_steps(&self, bytes: &[u8]) -> Option<u32> {
        self.snapshot_step_reader().steps(bytes)
    }

    /// What [`World::snapshot_steps`] needs of this world, for a thread without one.
    pub fn snapshot_step_reader(&self) -> StepReader {
        let layout = self.snapshot_layout();
        StepReader {
            len: layout.len,
            at: layout.steps,
        }
    }

    /// Replaces this world's dynamic state with a snapshot of a world of the same scenario. A snapshot of
    /// another length or shape, or holding a state no world could reach, is an error and changes nothing.
    ///
    /// When this world is the state one step before the snapshot's (same episode seed, one step fewer, not
    /// ended), the coverage is derived rather than read (see the module's documentation): the result is
    /// the same, in a fraction of the time on a large map.
    pub fn restore_snapshot(&mut self, bytes: &[u8]) -> Result<Restored, SnapshotError> {
        self.check_snapshot_shape(bytes)?;
        if self.restore_next_step(bytes) {
            return Ok(Restored::NextStep);
        }
        self.check_snapshot_values(bytes)?;
        let layout = self.snapshot_layout();
        let mut r = Reader {
            bytes,
            at: layout.words,
        };
        let words = self.covered.words.len();
        for (word, value) in self.covered.words.iter_mut().zip(r.u64s(words)) {
            *word = value;
        }
        self.covered_count = r.u64();
        let map = std::sync::Arc::clone(self.map_arc());
        let cells = self.comm_uncovered.len();
        for (((c, fraction), value), &total) in self
            .comm_uncovered
            .iter_mut()
            .zip(self.comm_uncovered_fraction.iter_mut())
            .zip(r.u32s(cells))
            .zip(&map.comm_coverable)
        {
            *c = value;
            *fraction = if total > 0 {
                value as f32 / total as f32
            } else {
                0.0
            };
        }
        // Not checked against the bits (that would hash every covered point): a wrong digest only makes
        // the next step's restore a full one, when the derived coverage's digest disagrees with it.
        self.coverage_digest = r.u64();
        self.restore_all_but_coverage(bytes, &layout);
        Ok(Restored::Full)
    }

    /// Length, magic and the counts of bodies, workers, coverage words and coarse cells.
    fn check_snapshot_shape(&self, bytes: &[u8]) -> Result<(), SnapshotError> {
        let expected = self.snapshot_len();
        let mut r = Reader { bytes, at: 0 };
        if bytes.len() >= 4 && r.u32() == MAGIC_V1 {
            return Err(SnapshotError::OldLayout);
        }
        if bytes.len() != expected {
            return Err(SnapshotError::Length {
                got: bytes.len(),
                expected,
            });
        }
        r.at = 0;
        if r.u32() != MAGIC {
            return Err(SnapshotError::Magic);
        }
        if r.u32() as usize != self.body_count() || r.u32() as usize != self.worker_count() {
            return Err(SnapshotError::Shape("body counts differ"));
        }
        if r.u32() as usize != self.covered.words.len()
            || r.u32() as usize != self.comm_uncovered.len()
        {
            return Err(SnapshotError::Shape("coverage raster differs"));
        }
        Ok(())
    }

    /// Restores a snapshot of the step after this world's, deriving its coverage: covers the disc of every
    /// worker the snapshot credits with new points, at its position there, as [`World::step`] did. Keeps
    /// the result only if every worker covered as many new points as credited and the coverage digest
    /// matches; returns whether it did. If not (this world is not the step before, or the snapshot is
    /// damaged), the world is as it was and the caller restores the snapshot in full.
    fn restore_next_step(&mut self, bytes: &[u8]) -> bool {
        let layout = self.snapshot_layout();
        let at = |at: usize| Reader { bytes, at };
        let mut tail = at(layout.steps);
        let steps = tail.u32();
        let _ended = tail.take::<2>();
        let seed = tail.u64();
        if self.terminated
            || self.truncated
            || seed != self.seed
            || Some(steps) != self.steps.checked_add(1)
            || self.check_motion_values(bytes).is_err()
        {
            return false;
        }
        let credit = |i: usize| at(layout.workers + i * WORKER_LEN + CREDIT_AT).u32();
        let claimed: u64 = (0..self.worker_count()).map(|i| u64::from(credit(i))).sum();
        if self.covered_count.checked_add(claimed) != Some(at(layout.covered_count).u64()) {
            return false;
        }
        let (count_before, digest_before) = (self.covered_count, self.coverage_digest);
        self.journal.words.clear();
        self.journal.cells.clear();
        self.journal.active = true;
        let radius = self.scenario().workers.cover_radius;
        let mut agrees = true;
        for i in 0..self.worker_count() {
            let newly = credit(i);
            if newly == 0 {
                // Covered nothing new: its disc, if it covered at all, changes no bit.
                continue;
            }
            let mut r = at(layout.bodies + i * BODY_LEN);
            let centre = Vec2::new(r.f32(), r.f32());
            if self.cover_disc(centre, radius) != newly {
                agrees = false;
                break;
            }
        }
        self.journal.active = false;
        if !agrees || self.coverage_digest != at(layout.digest).u64() {
            for &(word, value) in self.journal.words.iter().rev() {
                self.covered.words[word] = value;
            }
            for &(cell, count, fraction) in self.journal.cells.iter().rev() {
                self.comm_uncovered[cell] = count;
                self.comm_uncovered_fraction[cell] = fraction;
            }
            self.covered_count = count_before;
            self.coverage_digest = digest_before;
            return false;
        }
        self.restore_all_but_coverage(bytes, &layout);
        true
    }

    /// Reads every field but the coverage bits, counts and digest (values already checked).
    fn restore_all_but_coverage(&mut self, bytes: &[u8], layout: &Layout) {
        let mut r = Reader {
            bytes,
            at: layout.bodies,
        };
        for b in 0..self.body_count() {
            self.pos[b] = Vec2::new(r.f32(), r.f32());
            self.heading[b] = r.f32();
            self.linear[b] = r.f32();
            self.angular[b] = r.f32();
        }
        for i in 0..self.worker_count() {
            self.energy[i] = r.f32();
            self.docked[i] = r.take::<1>()[0];
            self.dock_offset[i] = Vec2::new(r.f32(), r.f32());
            self.recharges[i] = r.u32();
            self.coverage_credit[i] = r.u32();
        }
        for t in self.turn_timer.iter_mut() {
            *t = r.f32();
        }
        r.at = layout.collisions;
        let agents = self.collisions.len();
        for (c, value) in self.collisions.iter_mut().zip(r.u32s(agents)) {
            *c = value;
        }
        self.total_collisions = r.u64();
        self.steps = r.u32();
        let [terminated, truncated] = r.take::<2>();
        self.terminated = terminated != 0;
        self.truncated = truncated != 0;
        self.seed = r.u64();
        let word_pos = u128::from_le_bytes(r.take());
        let stream = r.u64();
        self.rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(self.seed);
        self.rng.set_stream(stream);
        self.rng.set_word_pos(word_pos);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::point_hash;
    use crate::{EnergyMode, Scenario};

    /// The digest's definition, computed from the bits alone.
    fn digest_of_bits(world: &World) -> u64 {
        let mut digest = 0;
        for (idx, &word) in world.covered().words.iter().enumerate() {
            let mut bits = word;
            while bits != 0 {
                digest ^= point_hash(idx * 64 + bits.trailing_zeros() as usize);
                bits &= bits - 1;
            }
        }
        digest
    }

    #[test]
    fn the_digest_is_the_xor_of_point_hashes_over_the_covered_points() {
        let mut world = World::new(Scenario::load("corridor").unwrap(), EnergyMode::Soft);
        world.reset(4);
        assert_ne!(world.covered_count(), 0, "the workers cover their start");
        assert_eq!(world.coverage_digest(), digest_of_bits(&world));
        for step in 0..400u32 {
            let turn = if (step / 40) % 2 == 0 { 0.4 } else { -0.4 };
            world.step(&vec![[1.0, turn]; world.agent_count()]);
        }
        assert_eq!(world.coverage_digest(), digest_of_bits(&world));
        let covered = world.covered_count();
        // The end-game start covers everything but one disc, through its own loop.
        world.reset(5);
        world.precover_except(&[(world.position(0), 3.0)]);
        assert!(world.covered_count() > covered);
        assert_eq!(world.coverage_digest(), digest_of_bits(&world));
        world.reset(5);
        assert_eq!(world.coverage_digest(), digest_of_bits(&world));
    }
}
