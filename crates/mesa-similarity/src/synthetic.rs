//! Synthetic 3-D scene pairs (crate `mesa-synth`) as geometric pairs: rendered colour, and GT
//! correspondence fields from depth + pose with mesa-synth's depth-consistency test.

use mesa_core::Size;
use mesa_synth::gt::{warp_pixel_consistent, ViewGt};
use mesa_synth::{generate_pair, PairParams, PhotoSet, Viewpoint};

use crate::area::GrayImage;
use crate::data::GeometricPair;
use crate::eval::EvalPair;
use crate::geometry::CorrespondenceField;
use crate::SimilarityError;

/// Renders the synthetic pair of `seed` at the given viewpoint level (640×480).
pub fn synthetic_pair(
    seed: u64,
    viewpoint: Viewpoint,
    photos: &PhotoSet,
) -> Result<EvalPair, SimilarityError> {
    let mut params = PairParams::new(viewpoint);
    params.photo_count = photos.photos.len();
    params.lighting_change = seed % 2 == 1;
    let pair = generate_pair(seed, &params).map_err(|e| SimilarityError::BadParameter {
        name: "synthetic seed",
        message: format!("{seed}: {e}"),
    })?;
    let views = pair.render(photos);
    let gts = [0, 1].map(|i| ViewGt {
        intrinsics: &pair.cameras[i].intrinsics,
        depth: &views[i].depth,
    });
    let size = views[0].colour.size();
    let field = |s: usize, d: usize| {
        let rel = mesa_synth::gt::relative_pose(
            &pair.cameras[s].world_from_camera,
            &pair.cameras[d].world_from_camera,
        );
        let mut target_xy = Vec::with_capacity(size.area());
        for y in 0..size.height {
            for x in 0..size.width {
                target_xy.push(
                    match warp_pixel_consistent(x, y, &gts[s], &gts[d], &rel, 0.02) {
                        Some((w, _)) => [w.x as f32, w.y as f32],
                        None => [f32::NAN; 2],
                    },
                );
            }
        }
        CorrespondenceField {
            source_size: size,
            target_size: Size::new(size.width, size.height),
            target_xy,
        }
    };
    let geometry = GeometricPair {
        name: format!("synth seed {seed} {viewpoint:?}"),
        gray0: GrayImage::from_rgb(&views[0].colour),
        gray1: GrayImage::from_rgb(&views[1].colour),
        field01: field(0, 1),
        field10: field(1, 0),
    };
    let [v0, v1] = views;
    Ok(EvalPair {
        rgb0: v0.colour,
        rgb1: v1.colour,
        geometry,
    })
}
