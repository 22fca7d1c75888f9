//! [`PairRunner`]: the pipeline reading images and mask files by path, with the mask cache
//! (`mesa match` and every `mesa batch` worker).

use std::path::{Path, PathBuf};

use anyhow::Context;
use mesa::{MatchFile, Pipeline};
use mesa_core::{Masks, RgbImage};

use crate::cmd_match::MatchOptions;

/// One matched pair: its match file and the two images.
pub struct PairOutput {
    /// The match file.
    pub file: MatchFile,
    /// The two images.
    pub images: (RgbImage, RgbImage),
}

/// A [`Pipeline`] reading images and mask files by path, with an optional mask cache.
pub struct PairRunner {
    pipeline: Pipeline,
    mask_cache: Option<PathBuf>,
}

impl PairRunner {
    /// Loads the pipeline `options` ask for.
    pub fn new(options: &MatchOptions) -> anyhow::Result<Self> {
        Ok(Self {
            pipeline: Pipeline::new(options.pipeline_options()?)?,
            mask_cache: None,
        })
    }

    /// Keeps each segmented image's masks in `dir` (COCO RLE JSON named by the image file's
    /// content hash and the segmenter settings), so an image in many pairs is segmented once and
    /// a resumed batch segments nothing twice.
    pub fn with_mask_cache(mut self, dir: PathBuf) -> Self {
        remove_stale_temporaries(&dir);
        self.mask_cache = Some(dir);
        self
    }

    /// The similarity backend in use.
    pub fn similarity_name(&self) -> &'static str {
        self.pipeline.similarity_kind().name()
    }

    /// Matches one pair; `masks` = `None` segments the images (through the mask cache).
    pub fn run_pair(
        &self,
        image0_path: &Path,
        image1_path: &Path,
        masks: Option<(&Path, &Path)>,
    ) -> anyhow::Result<PairOutput> {
        let image0 = mesa::load_rgb(image0_path)?;
        let image1 = mesa::load_rgb(image1_path)?;
        let p = &self.pipeline;
        let t = std::time::Instant::now();
        let (masks0, masks1, segmented) = match masks {
            Some((m0, m1)) => (
                p.load_masks(m0, &image0)?,
                p.load_masks(m1, &image1)?,
                false,
            ),
            None => (
                self.cached_masks(image0_path, &image0)?,
                self.cached_masks(image1_path, &image1)?,
                true,
            ),
        };
        let masks_ms = t.elapsed().as_secs_f64() * 1e3;
        let mut pair = p.match_pair_with_masks(&image0, &image1, &masks0, &masks1)?;
        if segmented {
            pair.areas.stats.add_stage_ms("segmentation", masks_ms);
        }
        let file = pair.to_match_file(
            &crate::cmd_crop::absolute(image0_path),
            &crate::cmd_crop::absolute(image1_path),
        );
        Ok(PairOutput {
            file,
            images: (image0, image1),
        })
    }

    /// The masks of `image` (read from `path`): from the mask cache when there, else segmented
    /// (and stored there when there is a cache).
    fn cached_masks(&self, path: &Path, image: &RgbImage) -> anyhow::Result<Masks> {
        let segment = || {
            self.pipeline
                .segment(image)
                .with_context(|| format!("segmenting {}", path.display()))
        };
        let Some(dir) = &self.mask_cache else {
            return segment();
        };
        let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
        let file = dir.join(format!(
            "{}-{}.json",
            crate::content_hash(&bytes),
            self.pipeline.segmenter_tag()
        ));
        if file.is_file() {
            match self.pipeline.load_masks(&file, image) {
                Ok(m) => return Ok(m),
                Err(e) => tracing::warn!("mask cache {}: {e}; segmenting again", file.display()),
            }
        }
        let masks = segment()?;
        // Written whole or not at all; a failed write leaves no temporary behind.
        crate::atomic_out::AtomicOut::reserve(&file, "mask cache")?.commit_with(|tmp| {
            mesa_masks::write_coco_rle_json(tmp, &masks)
                .with_context(|| format!("writing {}", tmp.display()))
        })?;
        Ok(masks)
    }
}

/// How old a mask-cache temporary must be before it counts as left by a killed run (writers
/// of the same cache, such as parallel batch workers, hold theirs for milliseconds).
const STALE_TEMPORARY_AGE: std::time::Duration = std::time::Duration::from_secs(120);

/// Removes the temporaries ([`crate::atomic_out::temporary_path`]) a killed run left in the
/// mask cache `dir`.
fn remove_stale_temporaries(dir: &Path) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for entry in entries.flatten() {
        let name = entry.file_name();
        let is_temporary = name
            .to_str()
            .and_then(crate::atomic_out::temporary_target)
            .is_some();
        let stale = entry
            .metadata()
            .and_then(|m| m.modified())
            .ok()
            .and_then(|t| t.elapsed().ok())
            .is_some_and(|age| age > STALE_TEMPORARY_AGE);
        if is_temporary && stale {
            match std::fs::remove_file(entry.path()) {
                Ok(()) => tracing::info!("mask cache: removed stale {}", entry.path().display()),
                Err(e) => tracing::warn!("mask cache: {}: {e}", entry.path().display()),
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_old_temporaries_of_the_cache_are_removed() {
        let dir = std::env::temp_dir().join(format!("mesa-mask-cache-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let old = std::time::SystemTime::now() - std::time::Duration::from_secs(3600);
        let write = |name: &str, aged: bool| {
            let p = dir.join(name);
            std::fs::write(&p, "{}").unwrap();
            if aged {
                let f = std::fs::File::options().write(true).open(&p).unwrap();
                f.set_modified(old).unwrap();
            }
            p
        };
        let stale = write("0123abcd-sam32-640x480.tmp4242.json", true);
        let fresh = write("0123abcd-sam32-640x480.tmp4343.json", false);
        let cached = write("0123abcd-sam32-640x480.json", true);
        let other = write("notes.tmp.json", true);
        assert!(crate::atomic_out::temporary_target("notes.tmp.json").is_none());
        remove_stale_temporaries(&dir);
        assert!(!stale.exists());
        assert!(fresh.exists() && cached.exists() && other.exists());
        std::fs::remove_dir_all(&dir).ok();
    }
}
