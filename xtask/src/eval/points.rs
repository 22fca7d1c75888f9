//! The point half of `cargo xtask eval`: plain XFeat (`mesa points`, full images) against
//! MESA+XFeat (`mesa match --points`, A2PM inside the matched areas), side by side: matches per
//! pair, MMA@1/3/5 px against the GT warp (mean over pairs), relative-pose AUC@5/10/20 by the
//! LoFTR protocol (pairs with a GT pose only) and time per pair.

use std::fmt::Write as _;
use std::path::Path;
use std::process::Command;
use std::time::Instant;

use anyhow::{Context, Result};
use mesa_core::Correspondence;
use mesa_eval::auc::PoseAuc;
use mesa_eval::datasets::EvalPair;
use mesa_eval::gt::GtGeometry;
use mesa_eval::mma::{mma, MMA_THRESHOLDS_PX};
use mesa_eval::pose::{
    estimate_relative_pose, pose_error, EssentialEstimator, PoseConfig, PoseError,
};
use mesa_geometry::{Intrinsics, RigidTransform};
use serde_json::{json, Value};

use super::batch::{line_of, pair_output_path, Run};
use super::EvalItem;
use crate::stats::mean;

/// GT relative pose of a pair, with both cameras' intrinsics (OpenCV pixel-centre convention).
#[derive(Debug, Clone)]
pub struct PoseGt {
    /// Intrinsics of image 0.
    pub k0: Intrinsics,
    /// Intrinsics of image 1.
    pub k1: Intrinsics,
    /// T_1←0.
    pub cam1_from_cam0: RigidTransform,
}

impl PoseGt {
    /// The pose GT of a loaded pair, when it has both intrinsics and the pose.
    pub fn of_pair(pair: &EvalPair) -> Option<Self> {
        Some(Self {
            k0: pair.k0?,
            k1: pair.k1?,
            cam1_from_cam0: pair.cam1_from_cam0?,
        })
    }
}

/// Point metrics of one pair.
#[derive(Debug, Clone)]
pub struct PointPair {
    /// Pair name.
    pub name: String,
    /// Correspondences.
    pub matches: usize,
    /// MMA at 1/3/5 px (`None` when no match has a valid GT warp).
    pub mma: Option<[f64; 3]>,
    /// `max(R_err, t_err)` in degrees (180 when the estimation failed); `None` without GT pose.
    /// Pose by the LoFTR protocol (OpenCV RANSAC), the primary figure.
    pub pose_err_deg: Option<f64>,
    /// The same with the pose fitted by LO-MSAC (`mesa_eval::lo_msac`, MAGSAC++-class).
    pub pose_err_lo_deg: Option<f64>,
    /// Wall time per pair, ms.
    pub ms: f64,
}

/// Parses `[[x0, y0, x1, y1, score], …]`.
pub fn parse_correspondences(v: &Value) -> Vec<Correspondence> {
    v.as_array()
        .map(|a| {
            a.iter()
                .filter_map(|c| {
                    let f = |i: usize| c.get(i)?.as_f64().map(|x| x as f32);
                    Some(Correspondence {
                        x0: f(0)?,
                        y0: f(1)?,
                        x1: f(2)?,
                        y1: f(3)?,
                        score: f(4).unwrap_or(0.0),
                    })
                })
                .collect()
        })
        .unwrap_or_default()
}

/// MMA and pose error of `matches`.
pub fn point_metrics(
    name: &str,
    matches: &[Correspondence],
    gt: Option<&dyn GtGeometry>,
    pose: Option<&PoseGt>,
    ms: f64,
) -> PointPair {
    let mma = gt.and_then(|gt| {
        let m = mma(matches, gt, &MMA_THRESHOLDS_PX);
        (m.valid > 0).then(|| [m.accuracy[0], m.accuracy[1], m.accuracy[2]])
    });
    let pose_err = |estimator: EssentialEstimator| {
        let cfg = PoseConfig {
            estimator,
            ..PoseConfig::default()
        };
        pose.map(
            |p| match estimate_relative_pose(matches, &p.k0, &p.k1, &cfg) {
                Ok(Some(est)) => pose_error(&est.cam1_from_cam0, &p.cam1_from_cam0).max_deg(),
                _ => PoseError::FAILED.max_deg(),
            },
        )
    };
    PointPair {
        name: name.to_string(),
        matches: matches.len(),
        mma,
        pose_err_deg: pose_err(EssentialEstimator::Ransac),
        pose_err_lo_deg: pose_err(EssentialEstimator::LoMsac),
        ms,
    }
}

/// The plain full-image point matchers of the point half: `(table name, mesa points
/// --matcher)`.
const PLAIN_MATCHERS: [(&str, &str); 3] = [
    ("XFeat MNN (full image)", "mnn"),
    ("XFeat+LighterGlue (full image)", "lighterglue"),
    ("ALIKED+LightGlue (full image)", "aliked-lightglue"),
];

/// The point half of a set: every [`PLAIN_MATCHERS`] run on `items` (outputs under `out`;
/// unless `!plain`) against the points of MESA's `runs`, as the side-by-side table and its JSON.
pub(super) fn compare(
    mesa: &Path,
    items: &[EvalItem],
    out: &Path,
    runs: &[&Run],
    plain: bool,
) -> Result<(String, Value)> {
    let mut methods = Vec::new();
    for (name, matcher) in PLAIN_MATCHERS.into_iter().filter(|_| plain) {
        methods.push((name.to_string(), run_plain(mesa, items, out, matcher)?));
    }
    for r in runs {
        methods.push((
            format!("MESA+{} ({})", r.matcher, r.similarity),
            r.points.clone(),
        ));
    }
    Ok(table(&methods))
}

/// Runs `mesa points --matcher MATCHER` on every pair (each matcher's defaults) and
/// scores it.
fn run_plain(mesa: &Path, items: &[EvalItem], out: &Path, matcher: &str) -> Result<Vec<PointPair>> {
    let dir = out.join(format!("plain-{matcher}"));
    std::fs::create_dir_all(&dir)?;
    let mut results = Vec::new();
    for (i, item) in items.iter().enumerate() {
        let EvalItem { name, .. } = item;
        // `--eval-size`: the plain matchers see the evaluation-frame copies.
        let (image0, image1) = match &item.eval_frame {
            Some(f) => (&f.plain_image0, &f.plain_image1),
            None => (&item.image0, &item.image1),
        };
        let path = pair_output_path(&dir, line_of(i));
        let t = Instant::now();
        let status = Command::new(mesa)
            .arg("points")
            .args(["--matcher", matcher])
            .arg(image0)
            .arg(image1)
            .arg("--out")
            .arg(&path)
            .status()
            .with_context(|| format!("starting {}", mesa.display()))?;
        let wall_ms = t.elapsed().as_secs_f64() * 1e3;
        if !status.success() {
            eprintln!("mesa points failed on {name} ({status}); skipped");
            continue;
        }
        let v: Value = serde_json::from_str(&std::fs::read_to_string(&path)?)
            .with_context(|| format!("parsing {}", path.display()))?;
        let c = parse_correspondences(&v["correspondences"]);
        // In-process time (model loading excluded), as MESA's stage totals; the process wall
        // time only when an old binary wrote no stats.
        let ms = v["stats"]["timings_ms"]["total"]
            .as_f64()
            .unwrap_or(wall_ms);
        results.push(point_metrics(
            name,
            &c,
            item.gt.as_deref(),
            item.pose.as_ref(),
            ms,
        ));
    }
    Ok(results)
}

/// Summary of one method's point results.
pub fn summarise(rows: &[PointPair]) -> Value {
    let mma: Vec<[f64; 3]> = rows.iter().filter_map(|r| r.mma).collect();
    let errs: Vec<f64> = rows.iter().filter_map(|r| r.pose_err_deg).collect();
    let auc = (!errs.is_empty()).then(|| PoseAuc::from_errors(&errs).percent());
    let errs_lo: Vec<f64> = rows.iter().filter_map(|r| r.pose_err_lo_deg).collect();
    let auc_lo = (!errs_lo.is_empty()).then(|| PoseAuc::from_errors(&errs_lo).percent());
    let mma_mean = [0, 1, 2].map(|k| mean(mma.iter().map(|m| m[k])));
    json!({
        "pairs": rows.len(),
        "matches_per_pair": mean(rows.iter().map(|r| r.matches as f64)),
        "mma_1_3_5": mma_mean,
        "pose_pairs": errs.len(),
        "auc_5_10_20_percent": auc,
        "auc_lo_msac_5_10_20_percent": auc_lo,
        "ms_per_pair": mean(rows.iter().map(|r| r.ms)),
        "per_pair": rows.iter().map(|r| json!({"name": r.name, "matches": r.matches, "mma": r.mma, "pose_err_deg": r.pose_err_deg, "pose_err_lo_msac_deg": r.pose_err_lo_deg, "ms": r.ms})).collect::<Vec<_>>(),
    })
}

/// The side-by-side text table of `(method, rows)`.
fn table(methods: &[(String, Vec<PointPair>)]) -> (String, Value) {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "  {:<24} {:>5} {:>8} {:>6} {:>6} {:>6} {:>6} {:>6} {:>6} {:>6} {:>6} {:>6} {:>9}",
        "points",
        "pairs",
        "matches",
        "MMA@1",
        "MMA@3",
        "MMA@5",
        "AUC@5",
        "AUC@10",
        "AUC@20",
        "LO@5",
        "LO@10",
        "LO@20",
        "ms/pair"
    );
    let mut out = serde_json::Map::new();
    for (name, rows) in methods {
        let v = summarise(rows);
        let m = |k: usize| v["mma_1_3_5"][k].as_f64().unwrap_or(f64::NAN);
        let auc = |key: &str, k: usize| {
            v[key][k]
                .as_f64()
                .map_or_else(|| "—".to_string(), |x| format!("{x:.1}"))
        };
        let a = |k: usize| auc("auc_5_10_20_percent", k);
        let lo = |k: usize| auc("auc_lo_msac_5_10_20_percent", k);
        let _ = writeln!(
            s,
            "  {:<24} {:>5} {:>8.0} {:>6.3} {:>6.3} {:>6.3} {:>6} {:>6} {:>6} {:>6} {:>6} {:>6} {:>9.0}",
            name,
            rows.len(),
            v["matches_per_pair"].as_f64().unwrap_or(f64::NAN),
            m(0),
            m(1),
            m(2),
            a(0),
            a(1),
            a(2),
            lo(0),
            lo(1),
            lo(2),
            v["ms_per_pair"].as_f64().unwrap_or(f64::NAN),
        );
        out.insert(name.clone(), v);
    }
    (s, Value::Object(out))
}

#[cfg(test)]
mod tests {
    use super::*;
    use mesa_core::Size;
    use mesa_eval::gt::Homography;
    use mesa_geometry::Mat3;

    /// Image 1 = image 0 shifted by (+10, 0), both 100×100.
    fn shift() -> Homography {
        let size = Size::new(100, 100);
        let h = Mat3([[1.0, 0.0, 10.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]);
        Homography::new(h, size, size).unwrap()
    }

    #[test]
    fn correspondences_parse_and_score_against_the_warp() {
        let v = json!([
            [1.0, 2.0, 11.0, 2.0, 0.9],
            [5.0, 5.0, 17.0, 5.0],
            [95.0, 1.0, 0.0, 0.0, 1.0],
            "bad"
        ]);
        let c = parse_correspondences(&v);
        assert_eq!(c.len(), 3);
        let p = point_metrics("t", &c, Some(&shift()), None, 1.0);
        assert_eq!(p.matches, 3);
        // Two valid warps (the third leaves the image): errors 0 px and 2 px.
        assert_eq!(p.mma, Some([0.5, 1.0, 1.0]));
        assert_eq!(p.pose_err_deg, None);
        let s = summarise(&[p]);
        assert_eq!(s["auc_5_10_20_percent"], Value::Null);
        assert_eq!(s["matches_per_pair"], json!(3.0));
    }

    #[test]
    fn too_few_matches_count_as_a_failed_pose() {
        let gt = PoseGt {
            k0: Intrinsics::new(500.0, 500.0, 50.0, 50.0),
            k1: Intrinsics::new(500.0, 500.0, 50.0, 50.0),
            cam1_from_cam0: RigidTransform::IDENTITY,
        };
        let c = parse_correspondences(&json!([[1.0, 2.0, 11.0, 2.0, 0.9]]));
        let p = point_metrics("t", &c, None, Some(&gt), 1.0);
        assert_eq!(p.pose_err_deg, Some(180.0));
        assert_eq!(p.mma, None);
        let s = summarise(&[p]);
        assert_eq!(s["auc_5_10_20_percent"], json!([0.0, 0.0, 0.0]));
    }
}
