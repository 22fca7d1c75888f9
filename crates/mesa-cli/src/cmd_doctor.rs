//! `mesa doctor`: where this binary finds libtorch, the model weights and the similarity model,
//! and whether each is there. Exit 0 when everything the default pipeline needs is found, 1
//! otherwise (an installation fault, not bad input).

use std::path::Path;

use mesa_core::weights::{search_roots, Located};

/// Arguments of `mesa doctor`.
#[derive(clap::Args, Debug)]
pub struct Args {}

fn describe(what: &str, located: &Located) -> String {
    let state = if located.exists {
        match std::fs::metadata(&located.path) {
            Ok(m) if m.is_file() => format!("found ({:.1} MB)", m.len() as f64 / 1e6),
            Ok(_) => "found".to_string(),
            Err(e) => format!("unreadable ({e})"),
        }
    } else {
        "MISSING".to_string()
    };
    format!(
        "  {what:<22} {state:<18} {} [{}]",
        located.path.display(),
        located.found_by.describe()
    )
}

/// The libtorch shared library this process loaded (from `/proc/self/maps`, Linux only).
fn loaded_libtorch() -> Option<String> {
    let maps = std::fs::read_to_string("/proc/self/maps").ok()?;
    maps.lines()
        .filter_map(|l| l.split_whitespace().nth(5))
        .find(|p| {
            Path::new(p)
                .file_name()
                .is_some_and(|n| n == "libtorch_cpu.so")
        })
        .map(str::to_string)
}

/// Runs `mesa doctor`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    println!("mesa {}", env!("CARGO_PKG_VERSION"));
    match std::env::current_exe() {
        Ok(exe) => println!("executable: {}", exe.display()),
        Err(e) => println!("executable: unknown ({e})"),
    }
    // Touch libtorch so that its library is loaded, then say where it came from.
    let threads = tch::get_num_threads();
    println!(
        "libtorch: {} (CUDA {}, {threads} threads)",
        loaded_libtorch().unwrap_or_else(|| "loaded (path unknown)".into()),
        if tch::Cuda::is_available() {
            "available"
        } else {
            "not available"
        },
    );
    println!("search order: explicit flag, $MESA_WEIGHTS_DIR / $MESA_MODEL_DIR, then:");
    for root in search_roots() {
        println!("  {:<30} {}", root.origin.describe(), root.path.display());
    }
    let weights = [
        ("XFeat", mesa_xfeat::WEIGHTS_FILE),
        ("LighterGlue", mesa_lightglue::WEIGHTS_FILE),
        ("ALIKED", mesa_aliked::WEIGHTS_FILE),
        ("LightGlue (ALIKED)", mesa_lightglue::ALIKED_WEIGHTS_FILE),
        ("MobileSAM", mesa_sam::WEIGHTS_FILE),
    ];
    println!("weights:");
    let mut missing = Vec::new();
    for (name, file) in weights {
        let located = mesa_core::weights::locate_weights_file(file, None);
        println!("{}", describe(name, &located));
        if !located.exists {
            missing.push(name);
        }
    }
    let model = mesa::pipeline::locate_model_dir(None);
    println!("similarity model:");
    println!("{}", describe("model folder", &model));
    if model.exists {
        match mesa_similarity::ModelCard::load(&model.path) {
            Ok(card) => println!(
                "  card: backbone {}, head {} layers; pipeline default backend {} (mesa::defaults)",
                card.backbone,
                card.head.n_layers,
                mesa::defaults::SIMILARITY.name()
            ),
            Err(e) => {
                println!("  card: UNREADABLE ({e})");
                missing.push("model card");
            }
        }
    } else {
        missing.push("similarity model");
    }
    let segmenter = mesa::SegmenterOptions::default().kind();
    println!("default segmenter: {segmenter:?}");
    if missing.is_empty() {
        println!("ok: everything the default pipeline needs is found");
        return Ok(());
    }
    // An installation fault, not the user's input: exit 1.
    anyhow::bail!(
        "missing: {} (run `cargo xtask setup` in the project, or copy its `weights/` and \
         `models/` folders next to this executable or into $MESA_HOME)",
        missing.join(", ")
    )
}
