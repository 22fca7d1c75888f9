//! The real sets of `cargo xtask eval`: their pairs from mesa-eval's loaders
//! ([`mesa_eval::datasets`]), the masks they bring and `--masks` files.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use mesa_eval::datasets::{
    load_homography_set, load_named_set, load_pair_list, EvalPair, ScanNetScene,
};

use super::EvalItem;

/// The pairs of `set` under the data root `root`: the user sets `homography` and `scannet` /
/// `pairs` (`--pairs FILE`) have `root` as the set itself, the named sets
/// ([`mesa_eval::datasets::NAMED_SETS`]) lie in `root/<set>` (`pairs_file` overriding
/// `scannet-wide`'s list). `scannet-scene0002` brings its GT label maps (`label-filt/N.png`, a
/// real segmentation standing in for SAM) as masks.
pub(super) fn real_items(
    set: &str,
    root: &Path,
    pairs_file: Option<&Path>,
) -> Result<Vec<EvalItem>> {
    let pairs = match set {
        "homography" => load_homography_set(root)?,
        "scannet" | "pairs" => {
            let list = pairs_file.with_context(|| {
                format!("`{set}` needs --pairs FILE (SuperGlue pairs-with-gt or scene id0 id1)")
            })?;
            load_pair_list(list, root)?
        }
        named => load_named_set(named, root, pairs_file)?,
    };
    let label_maps = match set {
        "scannet-scene0002" => Some(ScanNetScene::open(&root.join(set))?),
        _ => None,
    };
    pairs
        .into_iter()
        .map(|pair| {
            let masks = label_maps
                .as_ref()
                .and_then(|scene| label_map_pair(scene, &pair));
            EvalItem::from_pair(pair, masks)
        })
        .collect()
}

/// The label maps of both images of a ScanNet pair, when both exist.
fn label_map_pair(scene: &ScanNetScene, pair: &EvalPair) -> Option<(PathBuf, PathBuf)> {
    Some((
        scene.label_map(&pair.image0)?,
        scene.label_map(&pair.image1)?,
    ))
}
/// Mask file (or SAM folder) of `image` under `masks_dir`, by its path relative to `base`.
fn mask_for(image: &Path, masks_dir: &Path, base: &Path) -> Option<PathBuf> {
    let rel = image
        .strip_prefix(base)
        .ok()
        .map(Path::to_path_buf)
        .or_else(|| image.file_name().map(PathBuf::from))?;
    let stem = masks_dir.join(rel.with_extension(""));
    ["json", "png", "npy"]
        .iter()
        .map(|e| stem.with_extension(e))
        .chain(std::iter::once(stem.clone()))
        .find(|p| p.exists())
}

/// Uses `--masks` files where both images of a pair have one.
pub(super) fn attach_masks(items: &mut [EvalItem], masks_dir: &Path, base: &Path) {
    let mut missing = 0;
    for it in items.iter_mut() {
        match (
            mask_for(&it.image0, masks_dir, base),
            mask_for(&it.image1, masks_dir, base),
        ) {
            (Some(a), Some(b)) => it.masks = Some((a, b)),
            _ => missing += 1,
        }
    }
    if missing > 0 {
        eprintln!(
            "--masks {}: {missing} of {} pairs have no mask file for both images; they use the built-in segmenter",
            masks_dir.display(),
            items.len()
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A named set loads through mesa-eval with its GT; `--masks` files are found by the image
    /// paths relative to the set root (any of the mask extensions); the user pair lists need
    /// `--pairs`.
    #[test]
    fn named_sets_load_with_gt_and_take_masks_by_relative_path() {
        let tmp = tempfile::tempdir().unwrap();
        let (root, masks) = (tmp.path().join("data"), tmp.path().join("masks"));
        let set = root.join("oxford-boat");
        std::fs::create_dir_all(&set).unwrap();
        std::fs::create_dir_all(masks.join("oxford-boat")).unwrap();
        let img = mesa_core::RgbImage::from_raw(32, 24, vec![7u8; 3 * 32 * 24]).unwrap();
        for n in [1, 2] {
            mesa::save_png(&set.join(format!("img{n}.png")), &img).unwrap();
        }
        std::fs::write(set.join("H1to2p"), "1 0 2\n0 1 0\n0 0 1\n").unwrap();
        let mut items = real_items("oxford-boat", &root, None).unwrap();
        assert_eq!(items.len(), 1);
        assert_eq!(items[0].name, "oxford-boat_1_2");
        let gt = items[0].gt.as_deref().expect("homography GT");
        assert_eq!(gt.warp_0to1(3.0, 4.0), Some((5.0, 4.0)));
        assert!(items[0].pose.is_none() && items[0].masks.is_none());

        std::fs::write(masks.join("oxford-boat/img1.json"), "[]").unwrap();
        attach_masks(&mut items, &masks, &root);
        assert!(items[0].masks.is_none(), "img2 has no mask file yet");
        std::fs::write(masks.join("oxford-boat/img2.png"), b"").unwrap();
        attach_masks(&mut items, &masks, &root);
        let want = (
            masks.join("oxford-boat/img1.json"),
            masks.join("oxford-boat/img2.png"),
        );
        assert_eq!(items[0].masks, Some(want));

        let Err(e) = real_items("scannet", &root, None) else {
            panic!("`scannet` without --pairs loaded")
        };
        assert!(e.to_string().contains("needs --pairs"), "{e}");
    }
}
