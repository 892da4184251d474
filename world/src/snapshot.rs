//! The whole dynamic state of a world as bytes, so another process can mirror it exactly: a runtime
//! publishes snapshots and agent processes plan on their restored copies.
//!
//! Layout (little endian): magic `TWS1`, body count, worker count, covered words, coarse cells, then every
//! field in a fixed order. [`World::restore_snapshot`] checks the shape against its own map and the values
//! for what a world can hold (finite numbers, a real station to be docked on, coverage counts that agree
//! with the coverage bits), and rejects anything else with an error, leaving the world unchanged.

use glam::Vec2;

use crate::world::World;

const MAGIC: u32 = u32::from_le_bytes(*b"TWS1");

/// Why a snapshot could not be restored.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum SnapshotError {
    #[error("snapshot is {got} bytes, expected {expected} for this scenario")]
    Length { got: usize, expected: usize },
    #[error("not a world snapshot (bad magic)")]
    Magic,
    #[error("snapshot of another scenario shape: {0}")]
    Shape(&'static str),
    #[error("snapshot holds an impossible state: {0}")]
    Value(&'static str),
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

impl World {
    /// Bytes of a snapshot of this world.
    pub fn snapshot_len(&self) -> usize {
        let bodies = self.body_count();
        let m = self.worker_count();
        let k = self.interferer_count();
        let agents = self.agent_count();
        5 * 4 // header
            + bodies * 5 * 4 // pos (2), heading, linear, angular
            + m * (4 + 1 + 8 + 4 + 4) // energy, docked, dock offset, recharges, credit
            + k * 4 // turn timers
            + self.covered.words.len() * 8
            + 8 // covered count
            + self.comm_uncovered.len() * 4
            + agents * 4 // collisions
            + 8 + 4 + 1 + 1 + 8 // total collisions, steps, terminated, truncated, seed
            + 16 + 8 // rng word position, stream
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
        let mut r = Reader { bytes, at: 5 * 4 };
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
        let map = self.map();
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
        if bytes.len() != self.snapshot_len() || bytes[..4] != MAGIC.to_le_bytes() {
            return None;
        }
        // The tail: steps, terminated, truncated, seed, rng word position, stream.
        let at = bytes.len() - (4 + 1 + 1 + 8 + 16 + 8);
        Some(u32::from_le_bytes(bytes[at..at + 4].try_into().ok()?))
    }

    /// Replaces this world's dynamic state with a snapshot of a world of the same scenario. A snapshot of
    /// another length or shape, or holding a state no world could reach, is an error and changes nothing.
    pub fn restore_snapshot(&mut self, bytes: &[u8]) -> Result<(), SnapshotError> {
        let expected = self.snapshot_len();
        if bytes.len() != expected {
            return Err(SnapshotError::Length {
                got: bytes.len(),
                expected,
            });
        }
        let mut r = Reader { bytes, at: 0 };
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
        self.check_snapshot_values(bytes)?;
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
        Ok(())
    }
}
