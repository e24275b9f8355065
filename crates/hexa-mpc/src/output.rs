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

/// A command whose flight (or some run of whose sweep) diverged: its outputs are written,
/// and it exits with [`DIVERGED_EXIT`], not with bad input's 1.
#[derive(Debug)]
pub struct Diverged(pub String);

impl std::fmt::Display for Diverged {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for Diverged {}

/// The exit status of a run that diverged (0: success; 1: bad input or an error; 2: bad
/// arguments).
pub const DIVERGED_EXIT: u8 = 3;

/// The file in an output directory naming the problem file whose results it holds.
pub const SOURCE: &str = ".hexa-mpc-source";

/// The problem file as the marker names it: its canonical path.
fn source_of(problem: &Path) -> String {
    fs::canonicalize(problem)
        .unwrap_or_else(|_| problem.to_path_buf())
        .display()
        .to_string()
}

/// Refuses to write `problem`'s results into `dir` when it holds another problem file's
/// (its marker names another file, or it has results of ours and no marker), unless
/// `force`: a copied file keeps its `name` key, and so its default `out/<name>/`, and would
/// silently replace the original's results. Returns the marker to write with the outputs.
pub fn claim_dir(dir: &Path, problem: &Path, force: bool, ours: &[&str]) -> Result<Staged> {
    prepare_dir(dir)?;
    let source = source_of(problem);
    if !force {
        match fs::read_to_string(dir.join(SOURCE)) {
            Ok(other) if other.trim() != source => bail!(
                "--out {}: holds the results of {}, not of {}: give another --out, or --force to replace them",
                dir.display(),
                other.trim(),
                source
            ),
            Ok(_) => {}
            Err(_) => {
                if let Some(f) = ours.iter().find(|f| dir.join(f).exists()) {
                    bail!(
                        "--out {}: holds a {f} that no run of {source} wrote: give another --out, or --force to replace it",
                        dir.display()
                    );
                }
            }
        }
    }
    Staged::write(dir, SOURCE, (source + "\n").as_bytes())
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
