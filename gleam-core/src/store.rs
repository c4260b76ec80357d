//! The sample store: samples from many sources, aged against a `now` that
//! the caller passes in.
//!
//! A deterministic state machine in the style of `quinn-proto`: inputs are
//! [`SampleStore::handle_batch`] and [`SampleStore::handle_timeout`]; outputs
//! are [`SampleStore::live_samples`], [`SampleStore::poll_timeout`] (when the
//! next batch will expire) and [`SampleStore::stats`]. It never reads a clock.
//!
//! * Age: a batch of capture time `t` is live at `now` while
//!   `now - t <= max_age_ms`. A batch from the future (clock skew) has age 0
//!   until `now` passes `t`; such batches are counted.
//! * Capacity: at most `capacity` samples. When a new batch would exceed it,
//!   the batches with the oldest capture time are evicted first (ties: the
//!   earliest inserted); a single batch larger than the capacity keeps its
//!   first `capacity` samples (sampling emits them in priority order).
//!   Everything evicted is counted.
//! * Multi-view override: the store keeps every live sample; where sources see
//!   the same direction, composition weights each by its reliability, so the
//!   more reliable sample counts more.

use crate::sampling::{Sample, SourceId};
use glam::Vec3;
use serde::Serialize;
use std::collections::BTreeMap;

/// Store limits.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StoreConfig {
    /// Samples older than this (milliseconds) are dropped.
    pub max_age_ms: i64,
    /// At most this many samples are held.
    pub capacity: usize,
}

/// One frame's samples from one source.
#[derive(Debug, Clone, PartialEq)]
pub struct Batch {
    /// The source that captured it.
    pub source: SourceId,
    /// Capture time in the store's clock, milliseconds (ages are measured from it).
    pub timestamp_ms: i64,
    /// The samples, most important first.
    pub samples: Vec<Sample>,
}

/// A held batch's identity: (capture time, insertion number). A batch keeps
/// its key while held; capacity eviction may shorten it (its oldest batch
/// loses its least important samples), so its identity with its length says
/// whether it changed.
pub type BatchKey = (i64, u64);

/// Counters of everything the store accepted or dropped.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct StoreStats {
    /// Samples accepted.
    pub accepted: u64,
    /// Samples in batches already too old on arrival.
    pub rejected_stale: u64,
    /// Samples rejected as invalid (non-finite, non-unit direction, negative
    /// radiance, non-positive reliability or footprint).
    pub rejected_invalid: u64,
    /// Samples that aged out.
    pub expired: u64,
    /// Samples evicted for capacity.
    pub evicted: u64,
    /// Batches that arrived with a capture time after `now`.
    pub future_batches: u64,
}

/// What one [`SampleStore::handle_batch`] did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct InsertReport {
    /// Samples of this batch now held.
    pub accepted: usize,
    /// Samples of this batch rejected as invalid.
    pub rejected_invalid: usize,
    /// Samples (of this or older batches) evicted to make room.
    pub evicted: usize,
}

/// Why a batch was not taken.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum InsertError {
    /// The batch was older than the age limit on arrival; it was counted in
    /// [`StoreStats::rejected_stale`].
    #[error("batch from source {source_id} is {age_ms} ms old, beyond the age limit of {max_age_ms} ms")]
    Stale {
        /// The source of the batch.
        source_id: SourceId,
        /// Its age at `now`.
        age_ms: i64,
        /// The store's limit.
        max_age_ms: i64,
    },
}

/// Whether a sample is fit to compose: finite, unit direction (within 1e-3),
/// non-negative radiance, positive finite reliability and footprint.
#[must_use]
pub fn sample_is_valid(s: &Sample) -> bool {
    // Every test evaluated, combined with `&` rather than `&&`: the same
    // truth (the tests have no effects), without a branch each (composers
    // call this for every sample of every composition).
    let (d, r) = (s.dir, s.radiance);
    let finite = |v: Vec3| v.x.is_finite() & v.y.is_finite() & v.z.is_finite();
    finite(d)
        & ((d.length_squared() - 1.0).abs() < 2e-3)
        & finite(r)
        & (r.min_element() >= 0.0)
        & s.reliability.is_finite()
        & (s.reliability > 0.0)
        & s.footprint_sr.is_finite()
        & (s.footprint_sr > 0.0)
}

/// Age of a batch captured at `t`, at `now_ms`; 0 for the future.
fn age(t: i64, now_ms: i64) -> i64 {
    now_ms.saturating_sub(t).max(0)
}

/// The store. See the module documentation for its rules.
#[derive(Debug, Clone)]
pub struct SampleStore {
    /// Age and capacity limits.
    config: StoreConfig,
    /// Live batches keyed by (capture time, insertion number): iteration
    /// order is eviction and expiry order.
    batches: BTreeMap<BatchKey, Batch>,
    /// Insertion counter, the tie-break of equal capture times.
    next_seq: u64,
    /// Samples held over all batches.
    len: usize,
    /// Counters.
    stats: StoreStats,
}

impl SampleStore {
    /// An empty store.
    #[must_use]
    pub fn new(config: StoreConfig) -> SampleStore {
        SampleStore { config, batches: BTreeMap::new(), next_seq: 0, len: 0, stats: StoreStats::default() }
    }

    /// The limits.
    #[must_use]
    pub fn config(&self) -> StoreConfig {
        self.config
    }

    /// Samples held (some may be past their age until the next
    /// [`SampleStore::handle_timeout`]).
    #[must_use]
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether nothing is held.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Counters so far.
    #[must_use]
    pub fn stats(&self) -> StoreStats {
        self.stats
    }

    /// Takes one batch at `now_ms`: drops it whole if already stale, drops its
    /// invalid samples, then evicts the oldest samples while over capacity.
    pub fn handle_batch(&mut self, mut batch: Batch, now_ms: i64) -> Result<InsertReport, InsertError> {
        self.handle_timeout(now_ms);
        let raw_age = now_ms.saturating_sub(batch.timestamp_ms);
        if raw_age > self.config.max_age_ms {
            self.stats.rejected_stale += batch.samples.len() as u64;
            return Err(InsertError::Stale { source_id: batch.source, age_ms: raw_age, max_age_ms: self.config.max_age_ms });
        }
        if raw_age < 0 {
            self.stats.future_batches += 1;
        }
        let before = batch.samples.len();
        batch.samples.retain(sample_is_valid);
        let rejected_invalid = before - batch.samples.len();
        self.stats.rejected_invalid += rejected_invalid as u64;
        let mut evicted = 0;
        if batch.samples.len() > self.config.capacity {
            evicted += batch.samples.len() - self.config.capacity;
            batch.samples.truncate(self.config.capacity);
        }
        let accepted = batch.samples.len();
        // Make room: oldest first. A new batch older than everything held is
        // itself the oldest, and evicting it again would be pointless, so it is
        // inserted first and the eviction loop treats it like any other.
        let key = (batch.timestamp_ms, self.next_seq);
        self.next_seq += 1;
        self.len += accepted;
        self.batches.insert(key, batch);
        while self.len > self.config.capacity {
            let Some(mut entry) = self.batches.first_entry() else { break };
            let excess = self.len - self.config.capacity;
            let n = entry.get().samples.len();
            if n <= excess {
                entry.remove();
                self.len -= n;
                evicted += n;
            } else {
                // Keep the batch's most important samples.
                entry.get_mut().samples.truncate(n - excess);
                self.len -= excess;
                evicted += excess;
            }
        }
        let accepted_kept = accepted.min(self.batches.get(&key).map_or(0, |b| b.samples.len()));
        self.stats.accepted += accepted as u64;
        self.stats.evicted += evicted as u64;
        Ok(InsertReport { accepted: accepted_kept, rejected_invalid, evicted })
    }

    /// Drops every batch older than the age limit at `now_ms`.
    pub fn handle_timeout(&mut self, now_ms: i64) {
        while let Some(entry) = self.batches.first_entry() {
            let t = entry.key().0;
            if age(t, now_ms) > self.config.max_age_ms {
                let n = entry.remove().samples.len();
                self.len -= n;
                self.stats.expired += n as u64;
            } else {
                break;
            }
        }
    }

    /// When the oldest held batch will expire (the first `now` at which
    /// [`SampleStore::handle_timeout`] drops something), if any.
    #[must_use]
    pub fn poll_timeout(&self) -> Option<i64> {
        self.batches.keys().next().map(|&(t, _)| t.saturating_add(self.config.max_age_ms).saturating_add(1))
    }

    /// Appends every sample live at `now_ms` to `out`, oldest batch first.
    pub fn live_samples(&self, now_ms: i64, out: &mut Vec<Sample>) {
        for (&(t, _), b) in &self.batches {
            if age(t, now_ms) <= self.config.max_age_ms {
                out.extend_from_slice(&b.samples);
            }
        }
    }

    /// Every batch live at `now_ms`, oldest first, with its key.
    pub fn live_batches(&self, now_ms: i64) -> impl Iterator<Item = (BatchKey, &Batch)> + '_ {
        let max_age = self.config.max_age_ms;
        self.batches.iter().filter(move |(&(t, _), _)| age(t, now_ms) <= max_age).map(|(&k, b)| (k, b))
    }

    /// Capture time of the oldest live batch at `now_ms`.
    #[must_use]
    pub fn oldest_live(&self, now_ms: i64) -> Option<i64> {
        self.batches.keys().map(|&(t, _)| t).find(|&t| age(t, now_ms) <= self.config.max_age_ms)
    }

    /// Live samples held per source at `now_ms`.
    #[must_use]
    pub fn per_source(&self, now_ms: i64) -> BTreeMap<SourceId, usize> {
        let mut m = BTreeMap::new();
        for (&(t, _), b) in &self.batches {
            if age(t, now_ms) <= self.config.max_age_ms {
                *m.entry(b.source).or_insert(0) += b.samples.len();
            }
        }
        m
    }
}
