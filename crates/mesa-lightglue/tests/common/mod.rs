//! Helpers shared by the integration tests.
#![allow(dead_code)]

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use mesa_lightglue::{resolve_weights_path, LightGlueConfig, LightGlueMatches, LighterGlue};
use tch::{Device, Tensor};

/// Loads LighterGlue from the default weights on the CPU (2 threads), or prints SKIPPED and
/// returns None when the weights have not been made yet (`cargo xtask setup`).
pub fn lighterglue_or_skip(config: LightGlueConfig) -> Option<LighterGlue> {
    mesa_lightglue::set_cpu_threads(2);
    let path = resolve_weights_path(None);
    if !path.exists() {
        eprintln!(
            "SKIPPED: LighterGlue weights {} missing (run `cargo xtask setup`)",
            path.display()
        );
        return None;
    }
    Some(LighterGlue::load_with(None, Device::Cpu, config).expect("weights load"))
}

/// The repository root (compile-time `MESA_PROJECT_ROOT`, else two levels above the crate).
pub fn project_root() -> PathBuf {
    match option_env!("MESA_PROJECT_ROOT") {
        Some(r) if !r.is_empty() => PathBuf::from(r),
        _ => PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../.."),
    }
}

/// Every tensor of a safetensors file by name.
pub fn read_tensors(path: &Path) -> HashMap<String, Tensor> {
    Tensor::read_safetensors(path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .into_iter()
        .collect()
}

/// `(i, j)` pairs of a `(S, 2)` i64 tensor and the `(S,)` scores.
pub fn reference_matches(matches: &Tensor, scores: &Tensor) -> (Vec<(usize, usize)>, Vec<f32>) {
    let flat = Vec::<i64>::try_from(matches.reshape([-1])).unwrap();
    let pairs = flat
        .chunks_exact(2)
        .map(|c| (c[0] as usize, c[1] as usize))
        .collect();
    (pairs, Vec::<f32>::try_from(scores).unwrap())
}

/// Parity figures of one comparison.
#[derive(Debug)]
pub struct Parity {
    pub ours: usize,
    pub theirs: usize,
    pub shared: usize,
    pub max_score_err: f32,
}

impl Parity {
    /// Shared pairs over the larger of the two match counts (1 when both are empty).
    pub fn ratio(&self) -> f64 {
        let n = self.ours.max(self.theirs);
        if n == 0 {
            1.0
        } else {
            self.shared as f64 / n as f64
        }
    }
}

/// Compares our matches with the reference's: ≥ 99 % of index pairs identical and, on the
/// shared pairs, scores within `tol`. Prints the figures.
pub fn assert_parity(
    what: &str,
    ours: &LightGlueMatches,
    theirs: &(Vec<(usize, usize)>, Vec<f32>),
    tol: f32,
) -> Parity {
    let reference: HashMap<(usize, usize), f32> = theirs
        .0
        .iter()
        .copied()
        .zip(theirs.1.iter().copied())
        .collect();
    let mut shared = 0;
    let mut max_err = 0f32;
    for (pair, score) in ours.matches.iter().zip(&ours.scores) {
        if let Some(r) = reference.get(pair) {
            shared += 1;
            max_err = max_err.max((score - r).abs());
        }
    }
    let p = Parity {
        ours: ours.len(),
        theirs: theirs.0.len(),
        shared,
        max_score_err: max_err,
    };
    eprintln!(
        "{what}: ours {} matches, python {}, {} identical ({:.2} %), max score error {:.2e} \
         (kept {}/{} points at the last layer)",
        p.ours,
        p.theirs,
        p.shared,
        100.0 * p.ratio(),
        p.max_score_err,
        ours.kept0,
        ours.kept1
    );
    assert!(
        p.ratio() >= 0.99,
        "{what}: only {:.2} % of the match pairs are identical",
        100.0 * p.ratio()
    );
    assert!(
        p.max_score_err <= tol,
        "{what}: score error {:e} exceeds {tol:e}",
        p.max_score_err
    );
    p
}

/// `(W, H)` of a 2-element i64 tensor.
pub fn size_of(t: &Tensor) -> mesa_core::Size {
    let v = Vec::<i64>::try_from(t).unwrap();
    mesa_core::Size::new(v[0] as u32, v[1] as u32)
}

/// Loads LightGlue for ALIKED from the default weights on the CPU (2 threads) with `config`,
/// or prints SKIPPED and returns None when the weights have not been made yet.
pub fn aliked_lightglue_or_skip(config: LightGlueConfig) -> Option<LighterGlue> {
    mesa_lightglue::set_cpu_threads(2);
    let path = mesa_lightglue::resolve_aliked_weights_path(None);
    if !path.exists() {
        eprintln!(
            "SKIPPED: LightGlue-for-ALIKED weights {} missing (run `cargo xtask setup`)",
            path.display()
        );
        return None;
    }
    Some(LighterGlue::load_file(&path, Device::Cpu, config).expect("weights load"))
}

/// The ALIKED fixture of crates/mesa-aliked (`tools/aliked_reference.py --fixture`).
pub fn aliked_fixture() -> HashMap<String, Tensor> {
    read_tensors(
        &PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("../mesa-aliked/tests/vectors/synthetic_pair.safetensors"),
    )
}
