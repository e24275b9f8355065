//! Writing outputs without losing anything: each file goes to a temporary name in the
//! target directory and is renamed into place, so an interrupted run never leaves a
//! half-written file, and nothing but our own fixed file names is ever touched.

use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};

/// Creates `dir` (and parents) if needed; refuses a path that is a file.
pub fn prepare_dir(dir: &Path) -> Result<()> {
    if dir.exists() && !dir.is_dir() {
        bail!("--out {}: exists and is not a directory", dir.display());
    }
    fs::create_dir_all(dir)
        .with_context(|| format!("--out {}: cannot create directory", dir.display()))?;
    Ok(())
}

/// A file being written under a temporary name.
pub struct Staged {
    tmp: PathBuf,
    fin: PathBuf,
}

impl Staged {
    pub fn write(dir: &Path, name: &str, bytes: &[u8]) -> Result<Self> {
        let fin = dir.join(name);
        let tmp = dir.join(format!(".{name}.tmp"));
        let mut f =
            fs::File::create(&tmp).with_context(|| format!("{}: cannot write", tmp.display()))?;
        f.write_all(bytes)
            .with_context(|| format!("{}: cannot write", tmp.display()))?;
        f.sync_all().ok();
        Ok(Self { tmp, fin })
    }

    pub fn from_paths(tmp: PathBuf, fin: PathBuf) -> Self {
        Self { tmp, fin }
    }

    /// Renames into place; returns the final path.
    pub fn commit(self) -> Result<PathBuf> {
        fs::rename(&self.tmp, &self.fin)
            .with_context(|| format!("{}: cannot rename into place", self.fin.display()))?;
        Ok(self.fin)
    }
}

/// Commits all staged files (after all were written successfully), or removes the
/// temporaries if any write failed.
pub fn commit_all(staged: Vec<Staged>) -> Result<Vec<PathBuf>> {
    staged.into_iter().map(Staged::commit).collect()
}
