//! libjpeg's error manager for JPEG decoding: the one place of this crate with `unsafe` code.
//!
//! libjpeg reports through two callbacks of its error manager. `error_exit` (a fatal error) must
//! not return: as in `mozjpeg`'s own manager, it unwinds out of the C code (built with unwinding
//! support) with the message. `emit_message` gets warnings (level −1) and trace messages
//! (level ≥ 0); libjpeg goes on after a warning, so a file with damaged entropy-coded data decodes
//! with whatever the decoder makes of it. Strict decoding unwinds on the first warning about
//! the image data instead, as libjpeg-turbo's TurboJPEG API does with `TJFLAG_STOPONWARNING`.
//! The unwind is caught by [`crate::decode`], which drops the decompressor
//! (`jpeg_destroy_decompress`, libjpeg's documented clean-up after an error exit).

use std::os::raw::c_int;

use mozjpeg::decompress::DecompressBuilder;
use mozjpeg_sys::{jpeg_common_struct, jpeg_error_mgr};

/// Why libjpeg stopped a decode: the payload of the unwind out of the C code.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) enum LibjpegStop {
    /// A fatal error (`error_exit`): libjpeg's message.
    Fatal(String),
    /// A warning about damaged image data, refused by strict decoding: libjpeg's message.
    Damaged(String),
}

/// Warnings strict decoding lets pass: about metadata that does not enter the pixels.
const HARMLESS_WARNINGS: [c_int; 1] = [
    // "Warning: unknown JFIF revision number": a version field of the APP0 header.
    mozjpeg_sys::JWRN_JFIF_MAJOR,
];

/// Whether the warning is "N extraneous bytes before marker M" for a marker that is not a
/// restart marker: padding some cameras write between header segments or before the end of
/// the image. It says nothing about the image data (extraneous bytes inside the scan come
/// before a restart marker, and the entropy-data walk bounds those before EOI).
fn is_harmless_padding(err: &mozjpeg_sys::jpeg_error_mgr) -> bool {
    let marker = err.msg_parm._bindgen_data_[1];
    err.msg_code == mozjpeg_sys::JWRN_EXTRANEOUS_DATA as c_int && !(0xD0..=0xD7).contains(&marker)
}

/// libjpeg's recommended size of a `format_message` buffer (`JMSG_LENGTH_MAX`, 200).
const MESSAGE_LENGTH_MAX: usize = 200;

/// A decompressor builder with this module's error manager: warnings about damaged image data
/// stop the decode when `refuse_damage`, and are ignored (libjpeg's behaviour) otherwise.
pub(crate) fn decompress_builder(refuse_damage: bool) -> DecompressBuilder<'static> {
    // SAFETY: `jpeg_std_error` fills every field of the manager (the all-zero value is a valid
    // starting point for this plain C struct of integers, pointers and optional functions).
    let mut err: jpeg_error_mgr = unsafe { std::mem::zeroed() };
    // SAFETY: `err` is a valid, exclusively borrowed manager; the tables it is pointed at are
    // libjpeg's static ones, so moving `err` afterwards is fine.
    unsafe {
        mozjpeg_sys::jpeg_std_error(&mut err);
    }
    err.error_exit = Some(unwind_fatal);
    err.emit_message = Some(if refuse_damage {
        unwind_on_damage
    } else {
        ignore_message
    });
    mozjpeg::Decompress::with_err(err)
}

/// `error_exit`: unwinds with the fatal error's message.
#[cold]
extern "C-unwind" fn unwind_fatal(cinfo: &mut jpeg_common_struct) {
    let message = format!("libjpeg fatal error: {}", formatted_message(cinfo));
    std::panic::resume_unwind(Box::new(LibjpegStop::Fatal(message)));
}

/// `emit_message` of strict decoding: unwinds on a warning other than [`HARMLESS_WARNINGS`].
#[cold]
extern "C-unwind" fn unwind_on_damage(cinfo: &mut jpeg_common_struct, msg_level: c_int) {
    if msg_level >= 0 {
        return; // A trace message.
    }
    // SAFETY: libjpeg calls back with `cinfo.err` pointing at the manager it was given, which
    // the decompressor owns for as long as `cinfo` lives.
    let Some(err) = (unsafe { cinfo.err.as_ref() }) else {
        return;
    };
    if HARMLESS_WARNINGS.contains(&err.msg_code) || is_harmless_padding(err) {
        return;
    }
    let message = formatted_message(cinfo);
    std::panic::resume_unwind(Box::new(LibjpegStop::Damaged(message)));
}

/// `emit_message` of lenient decoding: silent, as `mozjpeg`'s own manager.
#[cold]
extern "C-unwind" fn ignore_message(_cinfo: &mut jpeg_common_struct, _msg_level: c_int) {}

/// The text of the message `cinfo.err` holds, by libjpeg's `format_message`.
fn formatted_message(cinfo: &mut jpeg_common_struct) -> String {
    // SAFETY: as in `unwind_on_damage`.
    let Some(format) = (unsafe { cinfo.err.as_ref() }).and_then(|err| err.format_message) else {
        return "(no message)".to_string();
    };
    let mut buffer = [0u8; MESSAGE_LENGTH_MAX];
    // SAFETY: `format_message` writes at most `JMSG_LENGTH_MAX` bytes (NUL included) to its
    // `char *` argument; the binding declares it `&[u8; 80]`, so the pointer type is changed to
    // a mutable one of the same ABI, pointing at a buffer of that full size.
    unsafe {
        let format = std::mem::transmute::<
            unsafe extern "C-unwind" fn(&mut jpeg_common_struct, &[u8; 80]),
            unsafe extern "C-unwind" fn(&mut jpeg_common_struct, *mut u8),
        >(format);
        format(cinfo, buffer.as_mut_ptr());
    }
    let text = buffer.split(|&b| b == 0).next().unwrap_or_default();
    String::from_utf8_lossy(text).into_owned()
}
