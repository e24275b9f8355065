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

/// A file being written under a temporary name. Dropped before [`Staged::commit`] (a
/// failed write, a failed rename of it or of any file staged with it), it removes its
/// temporary: a failed run leaves nothing behind.
pub struct Staged {
    tmp: PathBuf,
    fin: PathBuf,
    committed: bool,
}

impl Staged {
    /// Writes `bytes` to a temporary beside `dir/name`.
    pub fn write(dir: &Path, name: &str, bytes: &[u8]) -> Result<Self> {
        let staged = Self::from_paths(dir.join(format!(".{name}.tmp")), dir.join(name));
        let tmp = &staged.tmp;
        let mut f =
            fs::File::create(tmp).with_context(|| format!("{}: cannot write", tmp.display()))?;
        f.write_all(bytes)
            .with_context(|| format!("{}: cannot write", tmp.display()))?;
        f.sync_all().ok();
        Ok(staged)
    }

    /// A temporary `tmp` (written, or about to be, by the caller) that becomes `fin`.
    pub fn from_paths(tmp: PathBuf, fin: PathBuf) -> Self {
        Self {
            tmp,
            fin,
            committed: false,
        }
    }

    /// Renames into place; returns the final path.
    pub fn commit(mut self) -> Result<PathBuf> {
        fs::rename(&self.tmp, &self.fin)
            .with_context(|| format!("{}: cannot rename into place", self.fin.display()))?;
        self.committed = true;
        Ok(self.fin.clone())
    }
}

impl Drop for Staged {
    fn drop(&mut self) {
        if !self.committed {
            // It may never have been created; either way nothing of it must stay.
            let _ = fs::remove_file(&self.tmp);
        }
    }
}

/// Commits all staged files (after all were written successfully); if a rename fails,
/// the files not yet renamed are removed with their temporaries.
pub fn commit_all(staged: Vec<Staged>) -> Result<Vec<PathBuf>> {
    staged.into_iter().map(Staged::commit).collect()
}
