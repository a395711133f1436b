//! Sweeps that outgrow one machine: a seeded Latin hypercube of designs, split into shards
//! (`--shard i/n`, one per node of a batch job array, each writing its own CSV), and the merge
//! that joins the shards' files into one table.

use std::path::{Path, PathBuf};

use rand::RngExt;
use rand::SeedableRng;
use rand::rngs::StdRng;
use rand::seq::SliceRandom;

use crate::error::{DesignError, Result};
use crate::evaluation_log::{Evaluation, read_csv};

/// Part `index` (from 0) of `count`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    pub index: usize,
    pub count: usize,
}

impl std::str::FromStr for Shard {
    type Err = String;

    /// Parses `i/n` with `0 <= i < n` (a Slurm array's `$SLURM_ARRAY_TASK_ID/$SLURM_ARRAY_TASK_COUNT`
    /// for `--array=0-(n-1)`).
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        let (i, n) = s
            .split_once('/')
            .ok_or_else(|| format!("--shard `{s}`: expected i/n, e.g. 0/4"))?;
        let index: usize = i
            .trim()
            .parse()
            .map_err(|_| format!("--shard `{s}`: `{i}` is not a whole number"))?;
        let count: usize = n
            .trim()
            .parse()
            .map_err(|_| format!("--shard `{s}`: `{n}` is not a whole number"))?;
        if count == 0 || index >= count {
            return Err(format!("--shard `{s}`: expected 0 <= i < n"));
        }
        Ok(Self { index, count })
    }
}

impl Shard {
    /// The whole batch as one shard.
    pub const WHOLE: Self = Self { index: 0, count: 1 };

    /// The points of a batch of `total` this shard evaluates: every `count`-th from `index`, so
    /// the shards' costs balance when cost varies along the batch.
    pub fn indices(&self, total: usize) -> Vec<usize> {
        (self.index..total).step_by(self.count).collect()
    }

    /// The CSV a shard writes in `dir`.
    pub fn file(&self, dir: &Path) -> PathBuf {
        dir.join(format!("sweep-{}-of-{}.csv", self.index, self.count))
    }
}

/// `samples` points of a Latin hypercube in `[0, 1]^k`: each axis cut into `samples` equal
/// strata, one point in each, the strata paired at random (McKay, Beckman & Conover 1979).
pub fn latin_hypercube(samples: usize, k: usize, seed: u64) -> Vec<Vec<f64>> {
    let mut rng = StdRng::seed_from_u64(seed);
    let mut points = vec![vec![0.0; k]; samples];
    for axis in 0..k {
        let mut strata: Vec<usize> = (0..samples).collect();
        strata.shuffle(&mut rng);
        for (point, stratum) in points.iter_mut().zip(strata) {
            point[axis] = (stratum as f64 + rng.random_range(0.0..1.0)) / samples as f64;
        }
    }
    points
}

/// Joins the `count` shard files of a sweep of `total` points in `dir`, checking that every
/// shard is there and every point appears once; rows in point order (at least one: a sweep of
/// no points is refused).
pub fn merge_shards(dir: &Path, count: usize, total: usize, names: &[String]) -> Result<Vec<Evaluation>> {
    let origin = dir.display().to_string();
    if total == 0 {
        return Err(DesignError::config(&origin, "a sweep of 0 points has nothing to merge"));
    }
    let mut rows = Vec::with_capacity(total);
    for index in 0..count {
        let path = Shard { index, count }.file(dir);
        if !path.exists() {
            return Err(DesignError::config(
                &path.display().to_string(),
                format!("shard {index}/{count} is missing: run `lantern design sweep --shard {index}/{count}`"),
            ));
        }
        rows.extend(read_csv(&path, names)?);
    }
    rows.sort_by_key(|e| e.index);
    for (expected, e) in rows.iter().enumerate() {
        if e.index != expected {
            let what = if e.index < expected { "twice" } else { "missing" };
            let point = if e.index < expected { e.index } else { expected };
            return Err(DesignError::config(
                &origin,
                format!("sweep point {point} is {what} in the shard files"),
            ));
        }
    }
    if rows.len() != total {
        return Err(DesignError::config(
            &origin,
            format!("the shards hold {} of the sweep's {total} points", rows.len()),
        ));
    }
    Ok(rows)
}
