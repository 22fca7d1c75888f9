//! `.npy` parsing (header and data) through the loader. Never panics.
#![no_main]

use libfuzzer_sys::fuzz_target;
use mesa_masks::{load_bytes, LoadOptions};

fuzz_target!(|data: &[u8]| {
    // Always an .npy (the magic is prepended when missing), so the fuzzer explores its header.
    let mut bytes = Vec::with_capacity(data.len() + 6);
    if !data.starts_with(b"\x93NUMPY") {
        bytes.extend_from_slice(b"\x93NUMPY");
    }
    bytes.extend_from_slice(data);
    let opts = LoadOptions {
        graph_frame: Some(mesa_core::Size::new(16, 12)),
        ..Default::default()
    };
    let _ = load_bytes(std::path::Path::new("fuzz.npy"), &bytes, &opts);
});
