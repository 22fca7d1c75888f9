//! Helpers shared by the `mesa` binary's integration tests (`mod common;` in each test file).
#![allow(dead_code)]

use std::path::PathBuf;
use std::process::Command;

/// The `mesa` binary under test; `MESA_TEST_BIN=/path/to/mesa` runs the tests against another
/// build (for example an older one, to see them fail).
pub fn mesa() -> Command {
    let bin = std::env::var_os("MESA_TEST_BIN")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_BIN_EXE_mesa")));
    Command::new(bin)
}

/// A fresh, empty folder `<target tmp>/<suite>/<name>`.
pub fn dir(suite: &str, name: &str) -> PathBuf {
    let d = PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
        .join(suite)
        .join(name);
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Whether the XFeat weights are installed; a loud skip when they are not (the caller returns),
/// a failure under `MESA_REQUIRE_ASSETS=1`.
#[cfg(feature = "torch")]
pub fn weights_present() -> bool {
    mesa_testkit::require_weights(mesa_xfeat::resolve_weights_path(None), "XFeat weights").is_some()
}

/// Whether the LighterGlue weights are installed ([`weights_present`] for them).
#[cfg(feature = "torch")]
pub fn lighterglue_weights_present() -> bool {
    mesa_testkit::require_weights(
        mesa_lightglue::resolve_weights_path(None),
        "LighterGlue weights",
    )
    .is_some()
}

/// Whether the ALIKED weights are installed ([`weights_present`] for them).
#[cfg(feature = "torch")]
pub fn aliked_weights_present() -> bool {
    mesa_testkit::require_weights(mesa_aliked::resolve_weights_path(None), "ALIKED weights")
        .is_some()
}

/// Whether the ALIKED and the LightGlue-for-ALIKED weights are installed ([`weights_present`]
/// for them).
#[cfg(feature = "torch")]
pub fn aliked_lightglue_weights_present() -> bool {
    aliked_weights_present()
        && mesa_testkit::require_weights(
            mesa_lightglue::resolve_aliked_weights_path(None),
            "LightGlue-for-ALIKED weights",
        )
        .is_some()
}

/// Renders synthetic pair 3 (small viewpoint change) with its exact masks into `d` as
/// `view0.png`, `view1.png`, `masks0.json`, `masks1.json`; returns those paths in that order.
#[cfg(feature = "torch")]
pub fn synthetic_pair(d: &std::path::Path) -> [PathBuf; 4] {
    synthetic_pair_with(d, 3, mesa_synth::Viewpoint::Small)
}

/// [`synthetic_pair`] for any seed and viewpoint change.
#[cfg(feature = "torch")]
pub fn synthetic_pair_with(
    d: &std::path::Path,
    seed: u64,
    viewpoint: mesa_synth::Viewpoint,
) -> [PathBuf; 4] {
    std::fs::create_dir_all(d).unwrap();
    let pair = mesa_synth::generate_pair(seed, &mesa_synth::PairParams::new(viewpoint)).unwrap();
    let views = pair.render(&mesa_synth::PhotoSet::default());
    let paths = [
        d.join("view0.png"),
        d.join("view1.png"),
        d.join("masks0.json"),
        d.join("masks1.json"),
    ];
    for (i, v) in views.iter().enumerate() {
        mesa_synth::io::write_rgb_png(&paths[i], &v.colour).unwrap();
        let (mut masks, surfaces) = mesa_synth::io::view_masks(&pair.scene, v);
        masks.entries.extend(surfaces.entries);
        mesa_masks::write_coco_rle_json(&paths[2 + i], &masks).unwrap();
    }
    paths
}
