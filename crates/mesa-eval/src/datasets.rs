//! Dataset loaders: homography sets (Oxford, HPatches), RGB-D sequences, ScanNet.
//!
//! Every loader yields [`EvalPair`]s: two image paths, optional intrinsics and relative pose
//! T_1←0, and a [`GtSpec`] telling how to build the pair's [`GtGeometry`] (built lazily by
//! [`EvalPair::load_gt`], so a 1500-pair list does not hold 3000 depth maps). Relative poses from
//! camera-to-world poses P are `T_j←i = P_j⁻¹ · P_i`. Bad files give [`EvalError`]s naming the
//! file and, for text files, the line.

use std::path::{Path, PathBuf};

use mesa_core::Size;

use crate::error::EvalError;
use crate::gt::{DepthMap, DepthPose, GtGeometry, Homography};
use mesa_geometry::{Intrinsics, Mat3, RigidTransform};

/// How to build the GT geometry of a pair.
#[derive(Debug, Clone, PartialEq)]
pub enum GtSpec {
    /// No dense GT (pose metrics only, when a pose is known).
    None,
    /// A homography image 0 → image 1 in the dataset's pixel-centre convention.
    Homography {
        /// The dataset matrix (centre of pixel (0, 0) at (0, 0)).
        image1_from_image0_pixel_centre: Mat3,
    },
    /// Depth maps of both images (16-bit PGM/PNG) with the pair's intrinsics and pose.
    Depth {
        /// Depth file of image 0.
        depth0: PathBuf,
        /// Depth file of image 1.
        depth1: PathBuf,
        /// Metres per depth unit (0.001 for millimetres).
        metres_per_unit: f64,
    },
}

/// One image pair to evaluate.
#[derive(Debug, Clone, PartialEq)]
pub struct EvalPair {
    /// A unique name (`<set>_<id0>_<id1>`).
    pub name: String,
    /// Path of image 0.
    pub image0: PathBuf,
    /// Path of image 1.
    pub image1: PathBuf,
    /// Intrinsics of image 0 (for the file's resolution), when known.
    pub k0: Option<Intrinsics>,
    /// Intrinsics of image 1, when known.
    pub k1: Option<Intrinsics>,
    /// GT relative pose T_1←0, when known.
    pub cam1_from_cam0: Option<RigidTransform>,
    /// Dense GT.
    pub gt: GtSpec,
}

fn image_size(path: &Path) -> Result<Size, EvalError> {
    let (w, h) = image::image_dimensions(path).map_err(|e| EvalError::Image {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    Ok(Size::new(w, h))
}

impl EvalPair {
    /// Sizes of the two images (read from the file headers).
    pub fn image_sizes(&self) -> Result<(Size, Size), EvalError> {
        Ok((image_size(&self.image0)?, image_size(&self.image1)?))
    }
    /// Builds the pair's GT geometry; `Ok(None)` for [`GtSpec::None`].
    pub fn load_gt(&self) -> Result<Option<Box<dyn GtGeometry>>, EvalError> {
        let _span = tracing::info_span!("load_gt", pair = %self.name).entered();
        match &self.gt {
            GtSpec::None => Ok(None),
            GtSpec::Homography {
                image1_from_image0_pixel_centre,
            } => {
                let (s0, s1) = self.image_sizes()?;
                Ok(Some(Box::new(Homography::from_pixel_centre_convention(
                    *image1_from_image0_pixel_centre,
                    s0,
                    s1,
                )?)))
            }
            GtSpec::Depth {
                depth0,
                depth1,
                metres_per_unit,
            } => {
                let (s0, s1) = self.image_sizes()?;
                let missing = |what: &str| {
                    EvalError::Invalid(format!("pair {}: depth GT needs {what}", self.name))
                };
                let k0 = self.k0.ok_or_else(|| missing("K0"))?;
                let k1 = self.k1.ok_or_else(|| missing("K1"))?;
                let t = self.cam1_from_cam0.ok_or_else(|| missing("a pose"))?;
                let d0 = DepthMap::load(depth0, *metres_per_unit)?;
                let d1 = DepthMap::load(depth1, *metres_per_unit)?;
                Ok(Some(Box::new(DepthPose::new(d0, d1, k0, k1, s0, s1, t)?)))
            }
        }
    }
}

fn read_text(path: &Path) -> Result<String, EvalError> {
    std::fs::read_to_string(path).map_err(|e| EvalError::io(path, e))
}

fn parse_floats(path: &Path, line_no: usize, text: &str) -> Result<Vec<f64>, EvalError> {
    text.split_whitespace()
        .map(|tok| {
            tok.parse::<f64>()
                .map_err(|_| EvalError::parse(path, line_no, format!("not a number: {tok:?}")))
        })
        .collect()
}

/// The lines of a pair list that hold a pair, as `(1-based line number, whitespace-separated
/// fields)`: blank lines and lines starting with `#` are skipped.
fn pair_list_lines(text: &str) -> impl Iterator<Item = (usize, Vec<&str>)> {
    text.lines().enumerate().filter_map(|(i, line)| {
        let line = line.trim();
        let data = !line.is_empty() && !line.starts_with('#');
        data.then(|| (i + 1, line.split_whitespace().collect()))
    })
}

/// Reads a file holding exactly `n` numbers (whitespace/newline separated, `#` comments).
fn read_numbers(path: &Path, n: usize) -> Result<Vec<f64>, EvalError> {
    let text = read_text(path)?;
    let mut out = Vec::with_capacity(n);
    for (i, line) in text.lines().enumerate() {
        let line = line.split('#').next().unwrap_or("");
        out.extend(parse_floats(path, i + 1, line)?);
    }
    if out.len() != n {
        return Err(EvalError::parse(
            path,
            0,
            format!("expected {n} numbers, found {}", out.len()),
        ));
    }
    if let Some(v) = out.iter().find(|v| !v.is_finite()) {
        return Err(EvalError::parse(path, 0, format!("non-finite value {v}")));
    }
    Ok(out)
}

/// Reads a 3×3 row-major matrix file (Oxford `H1toNp`, HPatches `H_1_k`).
pub fn read_matrix3(path: &Path) -> Result<Mat3, EvalError> {
    let v = read_numbers(path, 9)?;
    Ok(Mat3::from_row_major(std::array::from_fn(|i| v[i])))
}

/// Reads a 4×4 row-major matrix file (ScanNet pose / intrinsic files).
pub fn read_matrix4(path: &Path) -> Result<[f64; 16], EvalError> {
    let v = read_numbers(path, 16)?;
    Ok(std::array::from_fn(|i| v[i]))
}

fn find_image(dir: &Path, stem: &str) -> Option<PathBuf> {
    ["png", "ppm", "pgm", "jpg", "jpeg"]
        .iter()
        .map(|ext| dir.join(format!("{stem}.{ext}")))
        .find(|p| p.is_file())
}

/// [`find_image`], or a layout error on `dir` saying `"<what> not found"`.
fn require_image(dir: &Path, stem: &str, what: &str) -> Result<PathBuf, EvalError> {
    find_image(dir, stem).ok_or_else(|| EvalError::Layout {
        path: dir.to_path_buf(),
        message: format!("{what} not found"),
    })
}

/// `pairs`, or a layout error on `dir` saying `message` when there is none.
fn non_empty(pairs: Vec<EvalPair>, dir: &Path, message: &str) -> Result<Vec<EvalPair>, EvalError> {
    if pairs.is_empty() {
        return Err(EvalError::Layout {
            path: dir.to_path_buf(),
            message: message.into(),
        });
    }
    Ok(pairs)
}

/// A pair with a homography GT read from `homography_file` and no intrinsics or pose.
fn homography_pair(
    name: String,
    image0: PathBuf,
    image1: PathBuf,
    homography_file: &Path,
) -> Result<EvalPair, EvalError> {
    Ok(EvalPair {
        name,
        image0,
        image1,
        k0: None,
        k1: None,
        cam1_from_cam0: None,
        gt: GtSpec::Homography {
            image1_from_image0_pixel_centre: read_matrix3(homography_file)?,
        },
    })
}

fn dir_name(dir: &Path) -> String {
    dir.file_name()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "set".into())
}

fn list_dir(dir: &Path) -> Result<Vec<PathBuf>, EvalError> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| EvalError::io(dir, e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .collect();
    v.sort();
    Ok(v)
}

/// An Oxford affine-covariant sequence folder: `imgN.{png,ppm,pgm,jpg}` and homographies
/// `H1toNp` (or `H1toN.txt`), each mapping img1 to imgN. One pair per homography file.
pub fn load_oxford(dir: &Path) -> Result<Vec<EvalPair>, EvalError> {
    let _span = tracing::info_span!("load_oxford", dir = %dir.display()).entered();
    let seq = dir_name(dir);
    let mut pairs = Vec::new();
    for path in list_dir(dir)? {
        let Some(file) = path.file_name().map(|f| f.to_string_lossy().into_owned()) else {
            continue;
        };
        let Some(rest) = file.strip_prefix("H1to") else {
            continue;
        };
        let digits: String = rest.chars().take_while(|c| c.is_ascii_digit()).collect();
        let tail = &rest[digits.len()..];
        if digits.is_empty() || !(tail == "p" || tail == ".txt" || tail.is_empty()) {
            continue;
        }
        let n: u32 = digits
            .parse()
            .map_err(|_| EvalError::parse(&path, 0, "bad frame number in the name"))?;
        let image0 = require_image(dir, "img1", "img1.*")?;
        let image1 = require_image(dir, &format!("img{n}"), &format!("img{n}.*"))?;
        pairs.push(homography_pair(
            format!("{seq}_1_{n}"),
            image0,
            image1,
            &path,
        )?);
    }
    pairs.sort_by(|a, b| a.name.cmp(&b.name));
    non_empty(pairs, dir, "no H1toN homography files")
}

/// HPatches: a root with sequence folders `v_*` (viewpoint) and `i_*` (illumination), each with
/// `1.ppm … 6.ppm` and `H_1_2 … H_1_6`. Pairs 1→k of every sequence, sequences sorted by name.
pub fn load_hpatches(root: &Path) -> Result<Vec<EvalPair>, EvalError> {
    let _span = tracing::info_span!("load_hpatches", root = %root.display()).entered();
    let mut pairs = Vec::new();
    for seq_dir in list_dir(root)? {
        let seq = dir_name(&seq_dir);
        if !seq_dir.is_dir() || !(seq.starts_with("v_") || seq.starts_with("i_")) {
            continue;
        }
        let image0 = require_image(&seq_dir, "1", "1.ppm")?;
        for k in 2..=6 {
            let h = seq_dir.join(format!("H_1_{k}"));
            if !h.is_file() {
                continue;
            }
            let image1 = require_image(&seq_dir, &k.to_string(), &format!("{k}.ppm"))?;
            pairs.push(homography_pair(
                format!("{seq}_1_{k}"),
                image0.clone(),
                image1,
                &h,
            )?);
        }
    }
    non_empty(pairs, root, "no HPatches sequences (v_*/i_* with H_1_k)")
}

/// A homography set of either layout: an Oxford sequence folder, a folder of Oxford sequence
/// folders, or an HPatches root.
pub fn load_homography_set(root: &Path) -> Result<Vec<EvalPair>, EvalError> {
    if let Ok(p) = load_oxford(root) {
        return Ok(p);
    }
    if let Ok(p) = load_hpatches(root) {
        return Ok(p);
    }
    let mut pairs = Vec::new();
    for d in list_dir(root)? {
        if d.is_dir() {
            if let Ok(p) = load_oxford(&d) {
                pairs.extend(p);
            }
        }
    }
    non_empty(
        pairs,
        root,
        "neither an Oxford (imgN + H1toNp) nor an HPatches (v_*/i_* + H_1_k) set",
    )
}

/// Parses a pose line `tx ty tz qx qy qz qw` (camera-to-world).
fn parse_pose_line(path: &Path, line_no: usize, line: &str) -> Result<RigidTransform, EvalError> {
    let v = parse_floats(path, line_no, line)?;
    if v.len() != 7 {
        return Err(EvalError::parse(
            path,
            line_no,
            format!(
                "expected `tx ty tz qx qy qz qw` (7 numbers), found {}",
                v.len()
            ),
        ));
    }
    if v.iter().any(|x| !x.is_finite()) {
        return Err(EvalError::parse(path, line_no, "non-finite pose value"));
    }
    let r = Mat3::from_quaternion(v[3], v[4], v[5], v[6])
        .ok_or_else(|| EvalError::parse(path, line_no, "zero quaternion"))?;
    Ok(RigidTransform::new(r, [v[0], v[1], v[2]]))
}

/// An RGB-D sequence folder: `color/N.png`, `depth/N.{pgm,png}` (16-bit, `metres_per_unit`),
/// `poses.txt` (line N = frame N, 1-based, camera-to-world `tx ty tz qx qy qz qw`), intrinsics
/// shared by colour and depth (registered), given or read from `intrinsics.txt` (`fx fy cx cy`).
#[derive(Debug, Clone)]
pub struct RgbdSequence {
    /// The folder.
    pub dir: PathBuf,
    /// Intrinsics of every frame.
    pub intrinsics: Intrinsics,
    /// Camera-to-world pose of frame N at index N − 1.
    pub world_from_camera: Vec<RigidTransform>,
    /// Metres per depth unit.
    pub metres_per_unit: f64,
}

impl RgbdSequence {
    /// Opens a sequence; `intrinsics = None` reads `intrinsics.txt` in the folder.
    pub fn open(
        dir: &Path,
        intrinsics: Option<Intrinsics>,
        metres_per_unit: f64,
    ) -> Result<Self, EvalError> {
        let _span = tracing::info_span!("open_rgbd", dir = %dir.display()).entered();
        let intrinsics = match intrinsics {
            Some(k) => k,
            None => {
                let p = dir.join("intrinsics.txt");
                let v = read_numbers(&p, 4)?;
                Intrinsics::new(v[0], v[1], v[2], v[3])
            }
        };
        let poses_path = dir.join("poses.txt");
        let text = read_text(&poses_path)?;
        let mut world_from_camera = Vec::new();
        for (i, line) in text.lines().enumerate() {
            let line = line.split('#').next().unwrap_or("").trim();
            if line.is_empty() {
                continue;
            }
            world_from_camera.push(parse_pose_line(&poses_path, i + 1, line)?);
        }
        if world_from_camera.is_empty() {
            return Err(EvalError::parse(&poses_path, 0, "no poses"));
        }
        Ok(Self {
            dir: dir.to_path_buf(),
            intrinsics,
            world_from_camera,
            metres_per_unit,
        })
    }
    /// Number of frames (pose lines).
    pub fn len(&self) -> usize {
        self.world_from_camera.len()
    }
    /// Whether the sequence has no frames.
    pub fn is_empty(&self) -> bool {
        self.world_from_camera.is_empty()
    }
    /// The pair of 1-based frames `i → j` (image 0 = frame i).
    pub fn pair(&self, i: usize, j: usize) -> Result<EvalPair, EvalError> {
        let pose = |n: usize| {
            n.checked_sub(1)
                .and_then(|k| self.world_from_camera.get(k))
                .ok_or_else(|| EvalError::Invalid(format!("frame {n} not in 1..={}", self.len())))
        };
        let (p_i, p_j) = (pose(i)?, pose(j)?);
        let color = self.dir.join("color");
        let depth = self.dir.join("depth");
        let need = |d: &Path, n: usize| require_image(d, &n.to_string(), &format!("frame {n}"));
        Ok(EvalPair {
            name: format!("{}_{i}_{j}", dir_name(&self.dir)),
            image0: need(&color, i)?,
            image1: need(&color, j)?,
            k0: Some(self.intrinsics),
            k1: Some(self.intrinsics),
            cam1_from_cam0: Some(RigidTransform::relative_from_camera_to_world(p_i, p_j)),
            gt: GtSpec::Depth {
                depth0: need(&depth, i)?,
                depth1: need(&depth, j)?,
                metres_per_unit: self.metres_per_unit,
            },
        })
    }
    /// Pairs `(i, i + step)` for every frame with a partner.
    pub fn pairs_with_step(&self, step: usize) -> Result<Vec<EvalPair>, EvalError> {
        (1..=self.len())
            .filter(|i| step > 0 && i + step <= self.len())
            .map(|i| self.pair(i, i + step))
            .collect()
    }
}

/// Intrinsics of the `rgbd-kinect` set (colour and depth registered), OpenCV convention.
pub const RGBD_KINECT_INTRINSICS: Intrinsics = Intrinsics::new(518.0, 519.0, 325.5, 253.5);

/// Metres per depth unit of the `rgbd-kinect` set (millimetres).
pub const RGBD_KINECT_METRES_PER_UNIT: f64 = 0.001;

/// Opens the `rgbd-kinect` set folder: an [`RgbdSequence`] with [`RGBD_KINECT_INTRINSICS`] and
/// millimetre depth.
pub fn open_rgbd_kinect(dir: &Path) -> Result<RgbdSequence, EvalError> {
    RgbdSequence::open(
        dir,
        Some(RGBD_KINECT_INTRINSICS),
        RGBD_KINECT_METRES_PER_UNIT,
    )
}

/// `<scene>/depth/<stem>.png` next to `<scene>/color/<stem>.jpg`, when it exists.
fn scannet_depth_for(image: &Path) -> Option<PathBuf> {
    let color_dir = image.parent()?;
    if color_dir.file_name()? != "color" {
        return None;
    }
    let p = color_dir
        .parent()?
        .join("depth")
        .join(format!("{}.png", image.file_stem()?.to_string_lossy()));
    p.is_file().then_some(p)
}

/// SuperGlue's `*_pairs_with_gt.txt`: per line `path0 path1 rot0 rot1 K0(9) K1(9) T_0to1(16)`
/// (38 tokens; paths relative to `image_root`; K for the images as stored; T_0to1 = T_1←0).
/// Depth GT is attached when `<scene>/depth/<stem>.png` exists next to `<scene>/color/<stem>.*`.
/// Only `rot0 = rot1 = 0` is supported (ScanNet's).
pub fn load_superglue_pairs(
    pairs_file: &Path,
    image_root: &Path,
) -> Result<Vec<EvalPair>, EvalError> {
    let _span = tracing::info_span!("load_superglue_pairs", file = %pairs_file.display()).entered();
    let text = read_text(pairs_file)?;
    let mut pairs = Vec::new();
    for (line_no, tok) in pair_list_lines(&text) {
        if tok.len() != 38 {
            return Err(EvalError::parse(
                pairs_file,
                line_no,
                format!(
                    "expected 38 fields (path0 path1 rot0 rot1 K0[9] K1[9] T_0to1[16]), found {}",
                    tok.len()
                ),
            ));
        }
        let nums = parse_floats(pairs_file, line_no, &tok[2..].join(" "))?;
        if nums.iter().any(|v| !v.is_finite()) {
            return Err(EvalError::parse(pairs_file, line_no, "non-finite value"));
        }
        if nums[0] != 0.0 || nums[1] != 0.0 {
            return Err(EvalError::parse(
                pairs_file,
                line_no,
                "EXIF rotations (rot0/rot1 ≠ 0) are not supported",
            ));
        }
        let k = |o: usize| {
            Intrinsics::from_matrix(&Mat3::from_row_major(std::array::from_fn(|j| nums[o + j])))
        };
        let t: [f64; 16] = std::array::from_fn(|j| nums[20 + j]);
        let image0 = image_root.join(tok[0]);
        let image1 = image_root.join(tok[1]);
        let gt = match (scannet_depth_for(&image0), scannet_depth_for(&image1)) {
            (Some(depth0), Some(depth1)) => GtSpec::Depth {
                depth0,
                depth1,
                metres_per_unit: 0.001,
            },
            _ => GtSpec::None,
        };
        let stem = |p: &str| {
            p.replace(['/', '\\'], "_")
                .rsplit_once('.')
                .map_or(p.to_string(), |s| s.0.to_string())
        };
        pairs.push(EvalPair {
            name: format!("{}__{}", stem(tok[0]), stem(tok[1])),
            image0,
            image1,
            k0: Some(k(2)),
            k1: Some(k(11)),
            cam1_from_cam0: Some(RigidTransform::from_matrix4(&t)),
            gt,
        });
    }
    Ok(pairs)
}

/// One ScanNet scene folder: `color/N.jpg`, `pose/N.txt` (4×4 camera-to-world),
/// `intrinsic/intrinsic_color.txt` (4×4; fx, fy, cx, cy read), optional `depth/N.png` (uint16
/// millimetres; assumed to cover the colour field of view, as the reference assumes).
#[derive(Debug, Clone)]
pub struct ScanNetScene {
    /// The scene folder.
    pub dir: PathBuf,
    /// Colour intrinsics (for the colour images as stored).
    pub intrinsics: Intrinsics,
}

impl ScanNetScene {
    /// Opens a scene folder.
    pub fn open(dir: &Path) -> Result<Self, EvalError> {
        let m = read_matrix4(&dir.join("intrinsic").join("intrinsic_color.txt"))?;
        Ok(Self {
            dir: dir.to_path_buf(),
            intrinsics: Intrinsics::new(m[0], m[5], m[2], m[6]),
        })
    }
    /// Frame ids that have a colour image, sorted numerically.
    pub fn frame_ids(&self) -> Result<Vec<u32>, EvalError> {
        let mut ids: Vec<u32> = list_dir(&self.dir.join("color"))?
            .iter()
            .filter_map(|p| p.file_stem()?.to_str()?.parse().ok())
            .collect();
        ids.sort_unstable();
        Ok(ids)
    }
    /// The camera-to-world pose of a frame (typed error for ScanNet's `-inf` invalid poses).
    pub fn world_from_camera(&self, id: u32) -> Result<RigidTransform, EvalError> {
        Ok(RigidTransform::from_matrix4(&read_matrix4(
            &self.dir.join("pose").join(format!("{id}.txt")),
        )?))
    }
    /// Every pair of frames `gap` frames apart (in [`ScanNetScene::frame_ids`] order), for
    /// each of `gaps` in turn.
    pub fn pairs_with_gaps(&self, gaps: &[usize]) -> Result<Vec<EvalPair>, EvalError> {
        let ids = self.frame_ids()?;
        let mut pairs = Vec::new();
        for &gap in gaps {
            for (k, &id0) in ids.iter().enumerate() {
                if let Some(&id1) = ids.get(k + gap) {
                    pairs.push(self.pair(id0, id1)?);
                }
            }
        }
        Ok(pairs)
    }
    /// The label map `label-filt/<stem>.png` of the scene's colour image `image` (a GT
    /// segmentation), when it exists.
    pub fn label_map(&self, image: &Path) -> Option<PathBuf> {
        let stem = image.file_stem()?.to_string_lossy();
        let p = self.dir.join("label-filt").join(format!("{stem}.png"));
        p.is_file().then_some(p)
    }
    /// The pair `id0 → id1`.
    pub fn pair(&self, id0: u32, id1: u32) -> Result<EvalPair, EvalError> {
        let color = self.dir.join("color");
        let need = |id: u32| require_image(&color, &id.to_string(), &format!("frame {id}"));
        let (image0, image1) = (need(id0)?, need(id1)?);
        let t = RigidTransform::relative_from_camera_to_world(
            &self.world_from_camera(id0)?,
            &self.world_from_camera(id1)?,
        );
        let depth = self.dir.join("depth");
        let (d0, d1) = (
            depth.join(format!("{id0}.png")),
            depth.join(format!("{id1}.png")),
        );
        let gt = if d0.is_file() && d1.is_file() {
            GtSpec::Depth {
                depth0: d0,
                depth1: d1,
                metres_per_unit: 0.001,
            }
        } else {
            GtSpec::None
        };
        Ok(EvalPair {
            name: format!("{}_{id0}_{id1}", dir_name(&self.dir)),
            image0,
            image1,
            k0: Some(self.intrinsics),
            k1: Some(self.intrinsics),
            cam1_from_cam0: Some(t),
            gt,
        })
    }
}

/// A ScanNet pair list under `root` (one scene folder per scene): lines
/// `sceneXXXX_YY_<id0>_<id1>` (the reference's `scannet_pairs.txt`) or `<scene> <id0> <id1>`.
pub fn load_scannet_pair_list(root: &Path, list: &Path) -> Result<Vec<EvalPair>, EvalError> {
    let text = read_text(list)?;
    let mut out = Vec::new();
    let mut scenes: std::collections::HashMap<String, ScanNetScene> = Default::default();
    for (line_no, tok) in pair_list_lines(&text) {
        let (scene, a, b) = match tok.as_slice() {
            [s, a, b] => (s.to_string(), *a, *b),
            [one] => {
                let parts: Vec<&str> = one.rsplitn(3, '_').collect();
                if parts.len() != 3 {
                    return Err(EvalError::parse(
                        list,
                        line_no,
                        "expected `scene_id0_id1` or `scene id0 id1`",
                    ));
                }
                (parts[2].to_string(), parts[1], parts[0])
            }
            _ => {
                return Err(EvalError::parse(
                    list,
                    line_no,
                    "expected `scene_id0_id1` or `scene id0 id1`",
                ))
            }
        };
        let id = |s: &str| {
            s.parse::<u32>()
                .map_err(|_| EvalError::parse(list, line_no, format!("bad frame id {s:?}")))
        };
        let (id0, id1) = (id(a)?, id(b)?);
        if !scenes.contains_key(&scene) {
            scenes.insert(scene.clone(), ScanNetScene::open(&root.join(&scene))?);
        }
        if let Some(s) = scenes.get(&scene) {
            out.push(s.pair(id0, id1)?);
        }
    }
    Ok(out)
}

/// A pair list of either layout: SuperGlue's `*_pairs_with_gt.txt`
/// ([`load_superglue_pairs`], paths relative to `root`), else a ScanNet list of scene folders
/// under `root` ([`load_scannet_pair_list`]). The error of a list that is neither names both
/// failures.
pub fn load_pair_list(list: &Path, root: &Path) -> Result<Vec<EvalPair>, EvalError> {
    load_superglue_pairs(list, root).or_else(|superglue| {
        load_scannet_pair_list(root, list)
            .map_err(|scannet| EvalError::Invalid(format!("{superglue}: {scannet}")))
    })
}

/// The evaluation sets under a data root, each in the folder of its name (docs/evaluation.md).
pub const NAMED_SETS: [&str; 5] = [
    "oxford-boat",
    "oxford-graf",
    "rgbd-kinect",
    "scannet-scene0002",
    "scannet-wide",
];

/// Frame gaps of the `scannet-scene0002` pairs ([`ScanNetScene::pairs_with_gaps`]).
pub const SCANNET_SCENE_FRAME_GAPS: [usize; 3] = [5, 10, 15];

/// Frame steps of the `rgbd-kinect` pairs ([`RgbdSequence::pairs_with_step`], in turn).
pub const RGBD_KINECT_FRAME_STEPS: [usize; 2] = [1, 2];

/// The pairs of the named set `name` ([`NAMED_SETS`]) in `root/<name>`: the Oxford
/// sequences' homography pairs, `rgbd-kinect` frames [`RGBD_KINECT_FRAME_STEPS`] apart,
/// `scannet-scene0002` frames [`SCANNET_SCENE_FRAME_GAPS`] apart, and `scannet-wide`'s SuperGlue
/// list (`pairs_with_gt.txt` in its folder, or `pairs_file`).
pub fn load_named_set(
    name: &str,
    root: &Path,
    pairs_file: Option<&Path>,
) -> Result<Vec<EvalPair>, EvalError> {
    let dir = root.join(name);
    match name {
        "oxford-boat" | "oxford-graf" => load_oxford(&dir),
        "rgbd-kinect" => {
            let seq = open_rgbd_kinect(&dir)?;
            let mut pairs = Vec::new();
            for step in RGBD_KINECT_FRAME_STEPS {
                pairs.extend(seq.pairs_with_step(step)?);
            }
            Ok(pairs)
        }
        "scannet-scene0002" => ScanNetScene::open(&dir)?.pairs_with_gaps(&SCANNET_SCENE_FRAME_GAPS),
        "scannet-wide" => {
            let list = pairs_file.map_or_else(|| dir.join("pairs_with_gt.txt"), Path::to_path_buf);
            load_superglue_pairs(&list, &dir)
        }
        other => Err(EvalError::Invalid(format!("unknown set {other:?}"))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmpdir(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("mesa-eval-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    /// A ScanNet scene folder `root/<name>` with frames `0..frames` (empty colour files, poses
    /// moving along x) and label maps for `labelled` frames.
    fn scannet_scene(root: &Path, name: &str, frames: u32, labelled: &[u32]) -> PathBuf {
        let d = root.join(name);
        for sub in ["color", "pose", "intrinsic", "label-filt"] {
            std::fs::create_dir_all(d.join(sub)).unwrap();
        }
        let k = "500 0 320 0\n0 500 240 0\n0 0 1 0\n0 0 0 1\n";
        std::fs::write(d.join("intrinsic/intrinsic_color.txt"), k).unwrap();
        for id in 0..frames {
            std::fs::write(d.join(format!("color/{id}.jpg")), b"").unwrap();
            let pose = format!("1 0 0 {id}\n0 1 0 0\n0 0 1 0\n0 0 0 1\n");
            std::fs::write(d.join(format!("pose/{id}.txt")), pose).unwrap();
        }
        for id in labelled {
            std::fs::write(d.join(format!("label-filt/{id}.png")), b"").unwrap();
        }
        d
    }

    #[test]
    fn scannet_scene_pairs_follow_the_gaps_and_find_label_maps() {
        let root = tmpdir("scannet-scene");
        let dir = scannet_scene(&root, "scene0002_00", 12, &[0, 5]);
        let scene = ScanNetScene::open(&dir).unwrap();
        let names: Vec<String> = scene
            .pairs_with_gaps(&[5, 10, 15])
            .unwrap()
            .into_iter()
            .map(|p| p.name)
            .collect();
        let want = [
            "scene0002_00_0_5",
            "scene0002_00_1_6",
            "scene0002_00_2_7",
            "scene0002_00_3_8",
            "scene0002_00_4_9",
            "scene0002_00_5_10",
            "scene0002_00_6_11",
            "scene0002_00_0_10",
            "scene0002_00_1_11",
        ];
        assert_eq!(names, want);
        let p = scene.pair(0, 5).unwrap();
        assert_eq!(
            scene.label_map(&p.image0),
            Some(dir.join("label-filt/0.png"))
        );
        assert_eq!(
            scene.label_map(&p.image1),
            Some(dir.join("label-filt/5.png"))
        );
        assert_eq!(scene.label_map(&dir.join("color/1.jpg")), None);
        // The named set: the same pairs with the evaluation's gaps.
        std::fs::rename(&dir, root.join("scannet-scene0002")).unwrap();
        let named = load_named_set("scannet-scene0002", &root, None).unwrap();
        assert_eq!(named.len(), want.len());
        assert_eq!(named[0].name, "scannet-scene0002_0_5");
        let e = load_named_set("no-such-set", &root, None)
            .unwrap_err()
            .to_string();
        assert!(e.contains("unknown set \"no-such-set\""), "{e}");
    }

    #[test]
    fn pair_lists_fall_back_to_scannet_and_name_both_failures() {
        let root = tmpdir("pair-list");
        scannet_scene(&root, "scene0707_00", 3, &[]);
        let list = root.join("pairs.txt");
        std::fs::write(&list, "scene0707_00 0 2\nscene0707_00_1_2\n").unwrap();
        let p = load_pair_list(&list, &root).unwrap();
        let names: Vec<&str> = p.iter().map(|p| p.name.as_str()).collect();
        assert_eq!(names, ["scene0707_00_0_2", "scene0707_00_1_2"]);
        std::fs::write(&list, "a b c d\n").unwrap();
        let e = load_pair_list(&list, &root).unwrap_err().to_string();
        assert!(
            e.contains("38 fields") && e.contains("scene_id0_id1"),
            "{e}"
        );
    }

    #[test]
    fn oxford_pairs_read_their_homographies_and_name_missing_images() {
        let d = tmpdir("oxford").join("boat");
        std::fs::create_dir_all(&d).unwrap();
        for f in ["img1.png", "img2.ppm"] {
            std::fs::write(d.join(f), b"").unwrap();
        }
        std::fs::write(d.join("H1to2p"), "1 0 5\n0 1 0\n0 0 1\n").unwrap();
        let p = load_oxford(&d).unwrap();
        assert_eq!(p.len(), 1);
        assert_eq!(
            (p[0].name.as_str(), &p[0].image1),
            ("boat_1_2", &d.join("img2.ppm"))
        );
        let GtSpec::Homography {
            image1_from_image0_pixel_centre: h,
        } = &p[0].gt
        else {
            panic!("homography GT expected: {:?}", p[0].gt)
        };
        assert_eq!(h.0[0][2], 5.0);
        std::fs::write(d.join("H1to3p"), "1 0 0\n0 1 0\n0 0 1\n").unwrap();
        let e = load_oxford(&d).unwrap_err().to_string();
        assert!(e.contains("img3.* not found"), "{e}");
    }

    #[test]
    fn pose_line_errors_name_file_and_line() {
        let d = tmpdir("poses");
        std::fs::write(d.join("intrinsics.txt"), "500 500 320 240\n").unwrap();
        std::fs::write(d.join("poses.txt"), "0 0 0 0 0 0 1\n0 0 0 0 0 1\n").unwrap();
        let e = RgbdSequence::open(&d, None, 0.001).unwrap_err().to_string();
        assert!(e.contains("poses.txt:2") && e.contains("7 numbers"), "{e}");
        std::fs::write(d.join("poses.txt"), "0 0 0 0 0 0 1\n1 0 0 0 0 x 1\n").unwrap();
        let e = RgbdSequence::open(&d, None, 0.001).unwrap_err().to_string();
        assert!(
            e.contains("poses.txt:2") && e.contains("not a number"),
            "{e}"
        );
        std::fs::write(d.join("poses.txt"), "0 0 0 0 0 0 1\n1 0 0 0 0 0 1\n").unwrap();
        let s = RgbdSequence::open(&d, None, 0.001).unwrap();
        assert_eq!(s.len(), 2);
        // frames missing on disk → a layout error naming the folder
        let e = s.pair(1, 2).unwrap_err().to_string();
        assert!(e.contains("color") && e.contains("frame 1"), "{e}");
        // relative pose: camera 2 sits 1 m along world x from camera 1 → T_2←1 moves points by −x
        let t = RigidTransform::relative_from_camera_to_world(
            &s.world_from_camera[0],
            &s.world_from_camera[1],
        );
        assert!((t.translation[0] + 1.0).abs() < 1e-12);
    }

    #[test]
    fn superglue_pairs_parse_and_reject() {
        let d = tmpdir("sg");
        let good =
            "a/color/1.jpg a/color/2.jpg 0 0 500 0 320 0 500 240 0 0 1 510 0 321 0 511 241 0 0 1 \
                    1 0 0 0.5 0 1 0 0 0 0 1 0 0 0 0 1\n";
        std::fs::write(d.join("p.txt"), format!("# comment\n{good}")).unwrap();
        let p = load_superglue_pairs(&d.join("p.txt"), &d).unwrap();
        assert_eq!(p.len(), 1);
        assert_eq!(p[0].k1.unwrap().fx, 510.0);
        assert_eq!(
            p[0].cam1_from_cam0.unwrap().translation,
            mesa_geometry::Vec3::new(0.5, 0.0, 0.0)
        );
        assert_eq!(p[0].gt, GtSpec::None);
        std::fs::write(d.join("p.txt"), format!("{good}a b 0 0 1 2\n")).unwrap();
        let e = load_superglue_pairs(&d.join("p.txt"), &d)
            .unwrap_err()
            .to_string();
        assert!(e.contains("p.txt:2") && e.contains("38 fields"), "{e}");
    }

    #[test]
    fn matrix_files_must_hold_nine_numbers() {
        let d = tmpdir("mat");
        std::fs::write(d.join("H1to2p"), "1 0 0\n0 1 0\n0 0\n").unwrap();
        let e = read_matrix3(&d.join("H1to2p")).unwrap_err().to_string();
        assert!(e.contains("H1to2p") && e.contains("expected 9"), "{e}");
        std::fs::write(d.join("H1to2p"), "1 0 0\n0 1 0\n0 0 one\n").unwrap();
        let e = read_matrix3(&d.join("H1to2p")).unwrap_err().to_string();
        assert!(e.contains("H1to2p:3"), "{e}");
    }
}
