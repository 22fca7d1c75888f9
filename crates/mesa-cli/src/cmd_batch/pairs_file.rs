//! The pairs file of `mesa batch`: one pair per line, `IMG0 IMG1 [MASKS0 MASKS1]`, quoted paths,
//! `#` comments (the format is described in the [module docs](super)); and `--shard i/n`.

use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::exit::InputContext;

/// One pair of the pairs file.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PairSpec {
    /// 1-based line number in the pairs file (the pair's name).
    pub line: usize,
    /// First image.
    pub image0: PathBuf,
    /// Second image.
    pub image1: PathBuf,
    /// Optional masks of both images.
    pub masks: Option<(PathBuf, PathBuf)>,
}

/// A line of the pairs file that is neither blank, a comment nor a pair.
#[derive(Debug, Clone, PartialEq)]
pub struct BadLine {
    /// 1-based line number.
    pub line: usize,
    /// The line as written.
    pub text: String,
    /// What is wrong, naming the file and the line.
    pub error: String,
}

/// A line of the pairs file that the batch reports on.
#[derive(Debug, Clone, PartialEq)]
pub enum Entry {
    /// A pair to match.
    Pair(PairSpec),
    /// A malformed line (reported as failed).
    Bad(BadLine),
}

impl Entry {
    /// The entry's 1-based line number.
    pub fn line(&self) -> usize {
        match self {
            Entry::Pair(p) => p.line,
            Entry::Bad(b) => b.line,
        }
    }
}

/// A pairs file as read: where it really is, its content hash and its entries.
pub struct PairsFile {
    /// The file's real path (symbolic links resolved).
    pub real_path: PathBuf,
    /// Content hash of the file.
    pub hash: String,
    /// Its pairs and malformed lines, in file order.
    pub entries: Vec<Entry>,
}

impl PairsFile {
    /// Reads and parses the pairs file at `path`; relative paths in it are taken from the folder
    /// of its real location.
    pub fn read(path: &Path) -> anyhow::Result<Self> {
        let real_path =
            std::fs::canonicalize(path).input_context(|| format!("reading {}", path.display()))?;
        let bytes = std::fs::read(&real_path)
            .input_context(|| format!("reading {}", real_path.display()))?;
        let text = std::str::from_utf8(&bytes)
            .input_context(|| format!("{}: not UTF-8 text", path.display()))?;
        let base = real_path
            .parent()
            .map(Path::to_path_buf)
            .unwrap_or_default();
        let entries = parse_pairs(text, &base, path)?;
        Ok(Self {
            hash: crate::content_hash(&bytes),
            real_path,
            entries,
        })
    }

    /// Keeps only shard `i` of `n` (the i-th of every n entries).
    pub fn keep_shard(&mut self, (i, n): (usize, usize)) {
        let entries = std::mem::take(&mut self.entries);
        self.entries = entries
            .into_iter()
            .enumerate()
            .filter(|(k, _)| k % n == i)
            .map(|(_, e)| e)
            .collect();
    }
}

/// Splits one line of a pairs file into its fields: whitespace separates them, double quotes
/// keep spaces (and `#`) inside one, `\"` and `\\` inside quotes stand for `"` and `\`; a `#` at
/// the start of a field starts a comment.
pub fn split_fields(line: &str) -> Result<Vec<String>, String> {
    let mut fields = Vec::new();
    let mut chars = line.chars().peekable();
    loop {
        while chars.next_if(|c| c.is_whitespace()).is_some() {}
        match chars.peek() {
            None | Some('#') => break,
            Some(_) => {}
        }
        let mut field = String::new();
        let mut in_quotes = false;
        while let Some(&c) = chars.peek() {
            if !in_quotes && c.is_whitespace() {
                break;
            }
            chars.next();
            match (in_quotes, c) {
                (_, '"') => in_quotes = !in_quotes,
                (true, '\\') => match chars.next_if(|&n| n == '"' || n == '\\') {
                    Some(n) => field.push(n),
                    None => field.push('\\'),
                },
                _ => field.push(c),
            }
        }
        if in_quotes {
            return Err(format!("field {}: unterminated quote", fields.len() + 1));
        }
        if field.is_empty() {
            return Err(format!("field {}: empty path", fields.len() + 1));
        }
        fields.push(field);
    }
    Ok(fields)
}

/// Parses a pairs file's text; relative paths are joined to `base`. A malformed line becomes an
/// [`Entry::Bad`]; only a file without any pair or malformed line is an error.
pub fn parse_pairs(text: &str, base: &Path, file: &Path) -> anyhow::Result<Vec<Entry>> {
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let mut entries = Vec::new();
    let p = |s: &str| {
        let path = PathBuf::from(s);
        if path.is_absolute() {
            path
        } else {
            base.join(path)
        }
    };
    for (i, raw) in text.lines().enumerate() {
        let line = i + 1;
        let bad = |error: String| {
            Entry::Bad(BadLine {
                line,
                text: raw.to_string(),
                error: format!("{}:{line}: {error}", file.display()),
            })
        };
        let fields = match split_fields(raw) {
            Ok(f) => f,
            Err(e) => {
                entries.push(bad(e));
                continue;
            }
        };
        let masks = match fields.len() {
            0 => continue,
            2 => None,
            4 => Some((p(&fields[2]), p(&fields[3]))),
            n => {
                entries.push(bad(format!(
                    "expected `IMG0 IMG1 [MASKS0 MASKS1]` (paths with spaces in double quotes), \
                     found {n} field{}",
                    if n == 1 { "" } else { "s" }
                )));
                continue;
            }
        };
        entries.push(Entry::Pair(PairSpec {
            line,
            image0: p(&fields[0]),
            image1: p(&fields[1]),
            masks,
        }));
    }
    if entries.is_empty() {
        crate::input_bail!("{}: no pairs", file.display());
    }
    Ok(entries)
}

/// `--shard i/n` for clap (its errors exit 2 and list the expected form).
pub fn parse_shard_arg(s: &str) -> Result<(usize, usize), String> {
    parse_shard(s).map_err(|e| e.to_string())
}

/// Parses `i/n`.
pub fn parse_shard(s: &str) -> anyhow::Result<(usize, usize)> {
    let (i, n) = s
        .split_once('/')
        .input_context(|| format!("--shard {s}: expected i/n"))?;
    let i: usize = i
        .trim()
        .parse()
        .input_context(|| format!("--shard {s}: bad index"))?;
    let n: usize = n
        .trim()
        .parse()
        .input_context(|| format!("--shard {s}: bad count"))?;
    if n == 0 || i >= n {
        crate::input_bail!("--shard {s}: need 0 ≤ i < n");
    }
    Ok((i, n))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pairs(text: &str) -> Vec<Entry> {
        parse_pairs(text, Path::new("/base"), Path::new("pairs.txt")).unwrap()
    }

    fn pair(e: &Entry) -> &PairSpec {
        match e {
            Entry::Pair(p) => p,
            Entry::Bad(b) => panic!("bad line: {b:?}"),
        }
    }

    #[test]
    fn pairs_file_parses_with_comments_and_masks() {
        let text = "# header\na.png b.png\n\n/abs/c.png d.png m0.json m1.json # trailing\n";
        let e = pairs(text);
        assert_eq!(e.len(), 2);
        assert_eq!(pair(&e[0]).line, 2);
        assert_eq!(pair(&e[0]).image0, PathBuf::from("/base/a.png"));
        assert_eq!(pair(&e[1]).image0, PathBuf::from("/abs/c.png"));
        assert_eq!(
            pair(&e[1]).masks,
            Some((
                PathBuf::from("/base/m0.json"),
                PathBuf::from("/base/m1.json")
            ))
        );
    }

    #[test]
    fn quoted_paths_keep_spaces() {
        let e = pairs("\"my dir/a b.png\" \"c.png\"\r\n\"x\\\"y.png\" \"back\\\\slash.png\"\n");
        assert_eq!(pair(&e[0]).image0, PathBuf::from("/base/my dir/a b.png"));
        assert_eq!(pair(&e[0]).image1, PathBuf::from("/base/c.png"));
        assert_eq!(pair(&e[1]).image0, PathBuf::from("/base/x\"y.png"));
        assert_eq!(pair(&e[1]).image1, PathBuf::from("/base/back\\slash.png"));
    }

    #[test]
    fn hash_inside_a_path_is_not_a_comment() {
        let e = pairs("a#1.png b.png #comment\n\"c #2.png\" d.png\n  # indented comment\n");
        assert_eq!(e.len(), 2);
        assert_eq!(pair(&e[0]).image0, PathBuf::from("/base/a#1.png"));
        assert_eq!(pair(&e[0]).image1, PathBuf::from("/base/b.png"));
        assert_eq!(pair(&e[1]).image0, PathBuf::from("/base/c #2.png"));
    }

    #[test]
    fn malformed_lines_are_entries_naming_file_and_line() {
        let e = pairs("a.png\nb.png c.png\n\"open.png d.png\nx y z\n\"\" e.png\n");
        assert_eq!(e.len(), 5);
        let bad: Vec<&BadLine> = e
            .iter()
            .filter_map(|e| match e {
                Entry::Bad(b) => Some(b),
                Entry::Pair(_) => None,
            })
            .collect();
        assert_eq!(
            bad.iter().map(|b| b.line).collect::<Vec<_>>(),
            vec![1, 3, 4, 5]
        );
        assert!(bad[0].error.starts_with("pairs.txt:1: expected"), "{bad:?}");
        assert!(bad[0].error.contains("found 1 field"), "{bad:?}");
        assert!(bad[1].error.contains("unterminated quote"), "{bad:?}");
        assert!(bad[2].error.contains("found 3 fields"), "{bad:?}");
        assert!(bad[3].error.contains("empty path"), "{bad:?}");
        assert_eq!(bad[1].text, "\"open.png d.png");
        assert_eq!(pair(&e[1]).line, 2);
        assert!(parse_pairs("# only comments\n", Path::new("."), Path::new("p.txt")).is_err());
    }

    #[test]
    fn shards_partition() {
        assert_eq!(parse_shard("1/3").unwrap(), (1, 3));
        assert!(parse_shard("3/3").is_err());
        assert!(parse_shard("x").is_err());
        let mut file = PairsFile {
            real_path: PathBuf::from("/p.txt"),
            hash: String::new(),
            entries: pairs("a b\nc d\ne f\ng h\n"),
        };
        file.keep_shard((1, 3));
        assert_eq!(
            file.entries.iter().map(Entry::line).collect::<Vec<_>>(),
            vec![2]
        );
    }
}
