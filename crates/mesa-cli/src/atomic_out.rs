//! Output files written whole or not at all: a temporary file next to the target, then a
//! rename. [`AtomicOut`] reserves the target before the work (`mesa match --out/--viz`,
//! `mesa points`); [`write_atomic`] writes one at once (`mesa batch`'s pair and summary files).
//! Both name the temporary file by [`temporary_path`]; [`temporary_target`] reads such a name
//! back (a resumed batch removes the temporaries a killed run left).

use std::path::{Path, PathBuf};

use anyhow::Context;

use crate::exit::InputContext;

/// An output file reserved before the work: its folder exists and a temporary file next to it
/// is open for writing; [`AtomicOut::commit`] writes it and renames it over the target. Dropped
/// uncommitted, it removes the temporary file.
pub struct AtomicOut {
    target: PathBuf,
    tmp: PathBuf,
    file: Option<std::fs::File>,
}

impl AtomicOut {
    /// Reserves `target` (`flag` names the option in errors): refuses a folder, creates the
    /// parent folder, opens its [`temporary_path`].
    pub fn reserve(target: &Path, flag: &str) -> anyhow::Result<Self> {
        if target.is_dir() {
            crate::input_bail!(
                "{flag} {}: the path is a folder, not a file",
                target.display()
            );
        }
        target
            .file_name()
            .input_context(|| format!("{flag} {}: not a file name", target.display()))?;
        if let Some(parent) = target.parent().filter(|p| !p.as_os_str().is_empty()) {
            if parent.exists() && !parent.is_dir() {
                crate::input_bail!(
                    "{flag} {}: {} is a file, not a folder",
                    target.display(),
                    parent.display()
                );
            }
            std::fs::create_dir_all(parent).input_context(|| {
                format!("{flag} {}: creating {}", target.display(), parent.display())
            })?;
        }
        let tmp = temporary_path(target);
        let file = std::fs::File::create(&tmp).input_context(|| {
            format!(
                "{flag} {}: cannot write next to it ({})",
                target.display(),
                tmp.display()
            )
        })?;
        Ok(Self {
            target: target.to_path_buf(),
            tmp,
            file: Some(file),
        })
    }

    /// [`AtomicOut::reserve`] for an optional output (`None`: nothing to reserve).
    pub fn reserve_optional(target: Option<&Path>, flag: &str) -> anyhow::Result<Option<Self>> {
        target.map(|t| Self::reserve(t, flag)).transpose()
    }

    /// Writes `contents` to the temporary file and renames it to the target.
    pub fn commit(self, contents: &[u8]) -> anyhow::Result<()> {
        self.commit_with(|tmp| {
            std::fs::write(tmp, contents).with_context(|| format!("writing {}", tmp.display()))
        })
    }

    /// Lets `write` write the temporary file (by its path), then renames it to the target.
    pub fn commit_with(
        mut self,
        write: impl FnOnce(&Path) -> anyhow::Result<()>,
    ) -> anyhow::Result<()> {
        drop(self.file.take());
        write_through(&self.tmp, &self.target, write)
    }
}

impl Drop for AtomicOut {
    fn drop(&mut self) {
        // Still holding the file: never committed (an error on the way); leave no temporary.
        if self.file.is_some() {
            let _ = std::fs::remove_file(&self.tmp);
        }
    }
}

/// The temporary file that `target` is written through by this thread:
/// `<stem>.tmp<pid>-<thread>.<ext>` in the same folder (the extension stays last: image writers
/// choose the format by it; the process id and the thread's number keep two processes, or two
/// `mesa batch` workers writing one mask-cache file, apart).
pub fn temporary_path(target: &Path) -> PathBuf {
    let name = target.file_name().unwrap_or(target.as_os_str());
    let mut tmp_name = Path::new(name).file_stem().unwrap_or(name).to_os_string();
    tmp_name.push(format!(".tmp{}-{}", std::process::id(), thread_number()));
    if let Some(ext) = Path::new(name).extension() {
        tmp_name.push(".");
        tmp_name.push(ext);
    }
    target.with_file_name(tmp_name)
}

/// A small number of the calling thread, the same for every call on it.
fn thread_number() -> usize {
    static NEXT: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
    thread_local! {
        static NUMBER: usize = NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    }
    NUMBER.with(|n| *n)
}

/// The target file name that the temporary file named `name` stands for, when `name` is a
/// [`temporary_path`] of any process or thread (`pair_00003.tmp4711-2.json` →
/// `pair_00003.json`; the older `pair_00003.tmp4711.json` too).
pub fn temporary_target(name: &str) -> Option<String> {
    let digits = |s: &str| !s.is_empty() && s.bytes().all(|b| b.is_ascii_digit());
    let is_tmp_pid = |s: &str| {
        s.strip_prefix("tmp")
            .is_some_and(|tag| match tag.split_once('-') {
                Some((pid, thread)) => digits(pid) && digits(thread),
                None => digits(tag),
            })
    };
    let (rest, last) = name.rsplit_once('.')?;
    if is_tmp_pid(last) {
        // No extension: `<name>.tmp<pid>`.
        return (!rest.is_empty()).then(|| rest.to_string());
    }
    let (stem, tmp) = rest.rsplit_once('.')?;
    (is_tmp_pid(tmp) && !stem.is_empty()).then(|| format!("{stem}.{last}"))
}

/// Writes `contents` to `target` whole or not at all: its [`temporary_path`], then a rename
/// (the temporary file is removed on failure). The target's folder must exist.
pub fn write_atomic(target: &Path, contents: &[u8]) -> anyhow::Result<()> {
    write_through(&temporary_path(target), target, |tmp| {
        std::fs::write(tmp, contents).with_context(|| format!("writing {}", tmp.display()))
    })
}

/// Lets `write` write `tmp`, then renames it to `target`; removes `tmp` when either fails.
fn write_through(
    tmp: &Path,
    target: &Path,
    write: impl FnOnce(&Path) -> anyhow::Result<()>,
) -> anyhow::Result<()> {
    let written = write(tmp).and_then(|()| {
        std::fs::rename(tmp, target)
            .with_context(|| format!("renaming {} to {}", tmp.display(), target.display()))
    });
    if written.is_err() {
        let _ = std::fs::remove_file(tmp);
    }
    written
}

/// A fresh, empty folder `<temp>/mesa-cli-<name>-<pid>` for a unit test's files.
#[cfg(test)]
pub fn scratch_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("mesa-cli-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn temporary_names_keep_the_extension_and_read_back() {
        let tmp = temporary_path(Path::new("/out/pair_00003.json"));
        let name = tmp.file_name().unwrap().to_str().unwrap();
        assert_eq!(
            name,
            format!(
                "pair_00003.tmp{}-{}.json",
                std::process::id(),
                thread_number()
            )
        );
        // Two threads (two `mesa batch` workers) write one target through different files.
        let other = std::thread::spawn(|| temporary_path(Path::new("/out/pair_00003.json")))
            .join()
            .unwrap();
        assert_ne!(other, tmp);
        assert_eq!(temporary_path(Path::new("/out/pair_00003.json")), tmp);
        assert_eq!(
            temporary_target("pair_00003.tmp17-4.json").as_deref(),
            Some("pair_00003.json")
        );
        assert_eq!(temporary_target("pair_00003.tmp17-.json"), None);
        assert_eq!(temporary_target("pair_00003.tmp-4.json"), None);
        assert_eq!(tmp.parent(), Some(Path::new("/out")));
        assert_eq!(temporary_target(name).as_deref(), Some("pair_00003.json"));
        let bare = temporary_path(Path::new("notes"));
        let bare = bare.to_str().unwrap();
        assert_eq!(temporary_target(bare).as_deref(), Some("notes"));
        assert_eq!(
            temporary_target("batch_summary.shard-0-of-2.tmp17.json").as_deref(),
            Some("batch_summary.shard-0-of-2.json")
        );
        for not_tmp in [
            "pair_00003.json",
            "pair_00003.json.tmp",
            "a.tmp.json",
            "a.tmpx1.json",
            ".tmp1",
            ".tmp1.json",
        ] {
            assert_eq!(temporary_target(not_tmp), None, "{not_tmp}");
        }
    }

    #[test]
    fn atomic_write_leaves_no_temporary() {
        let dir = scratch_dir("atomic-write");
        let p = dir.join("pair_00001.json");
        write_atomic(&p, b"{}\n").unwrap();
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "{}\n");
        let names: Vec<_> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names, vec![std::ffi::OsString::from("pair_00001.json")]);
        // A target whose folder is missing: an error, and no temporary anywhere.
        let e = write_atomic(&dir.join("missing/x.json"), b"x").unwrap_err();
        assert!(format!("{e:#}").contains("missing"), "{e:#}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn reserved_output_is_written_on_commit_and_removed_when_dropped() {
        let dir = scratch_dir("atomic-reserve");
        let target = dir.join("sub/viz.png");
        let out = AtomicOut::reserve(&target, "--viz").unwrap();
        assert!(temporary_path(&target).is_file());
        drop(out);
        assert!(!temporary_path(&target).exists() && !target.exists());
        AtomicOut::reserve(&target, "--viz")
            .unwrap()
            .commit(b"png")
            .unwrap();
        assert_eq!(std::fs::read(&target).unwrap(), b"png");
        assert!(!temporary_path(&target).exists());
        assert!(AtomicOut::reserve(&dir, "--viz").is_err(), "a folder");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
