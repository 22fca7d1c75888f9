//! Helpers shared by the integration tests.
#![allow(dead_code)]

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use mesa_lightglue::{resolve_weights_path, LightGlueConfig, LightGlueMatches, LighterGlue};
use tch::{Device, Tensor};

/// The default LighterGlue weights file, or None after a loud skip when it has not been made
/// yet (`cargo xtask setup`; a failure under `MESA_REQUIRE_ASSETS=1`).
pub fn lighterglue_weights_or_skip() -> Option<PathBuf> {
    mesa_testkit::require_weights(resolve_weights_path(None), "LighterGlue weights")
}

/// Loads LighterGlue from the default weights on the CPU (2 threads), or None after a loud skip
/// when the weights have not been made yet ([`lighterglue_weights_or_skip`]).
pub fn lighterglue_or_skip(config: LightGlueConfig) -> Option<LighterGlue> {
    mesa_lightglue::set_cpu_threads(2);
    lighterglue_weights_or_skip()?;
    Some(LighterGlue::load_with(None, Device::Cpu, config).expect("weights load"))
}

/// The default LightGlue-for-ALIKED weights file, or None after a loud skip when it has not
/// been made yet (`cargo xtask setup`; a failure under `MESA_REQUIRE_ASSETS=1`).
pub fn aliked_lightglue_weights_or_skip() -> Option<PathBuf> {
    mesa_testkit::require_weights(
        mesa_lightglue::resolve_aliked_weights_path(None),
        "LightGlue-for-ALIKED weights",
    )
}

/// Whether both weights files of ALIKED + LightGlue are installed (a loud skip, or a failure
/// under `MESA_REQUIRE_ASSETS=1`, for the first one missing).
pub fn aliked_and_lightglue_weights_or_skip() -> bool {
    mesa_testkit::require_weights(mesa_aliked::resolve_weights_path(None), "ALIKED weights")
        .is_some()
        && aliked_lightglue_weights_or_skip().is_some()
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
/// or None after a loud skip when the weights have not been made yet
/// ([`aliked_lightglue_weights_or_skip`]).
pub fn aliked_lightglue_or_skip(config: LightGlueConfig) -> Option<LighterGlue> {
    mesa_lightglue::set_cpu_threads(2);
    let path = aliked_lightglue_weights_or_skip()?;
    Some(LighterGlue::load_file(&path, Device::Cpu, config).expect("weights load"))
}

/// The ALIKED fixture of crates/mesa-aliked (`tools/aliked_reference.py --fixture`).
pub fn aliked_fixture() -> HashMap<String, Tensor> {
    read_tensors(
        &PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("../mesa-aliked/tests/vectors/synthetic_pair.safetensors"),
    )
}
