//! A file written row by row by a run that may stop anywhere: each frame's
//! rows are written together, straight to the file (no buffer outlives a
//! frame), so what is on disk is whole rows whatever ends the run. A write
//! that fails (a full disk, `ulimit -f`) cuts the file back to its last
//! whole row and names the file; a JSON array gets its closing bracket then
//! too, so that it still parses.

use std::fs::File;
use std::io::{Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

use vitped::error::{Error, Result};

/// One output file of rows (module docs).
pub struct RowFile {
    path: PathBuf,
    file: File,
    /// This frame's rows, not yet written.
    pending: Vec<u8>,
    /// Bytes on disk that end with a whole row.
    whole: u64,
    /// Written after the last row (`]` of a JSON array).
    closer: &'static [u8],
    /// Rows written, this frame's included.
    rows: usize,
    /// A write failed: the file holds its whole rows and takes no more.
    failed: bool,
}

impl RowFile {
    /// Makes `path` anew and writes `head` (a CSV header, `[`).
    pub fn create(path: &Path, head: &[u8], closer: &'static [u8]) -> Result<Self> {
        let file = File::create(path).map_err(|e| Error::io(path, e))?;
        let mut f = RowFile {
            path: path.to_path_buf(),
            file,
            pending: head.to_vec(),
            whole: 0,
            closer,
            rows: 0,
            failed: false,
        };
        f.commit()?;
        Ok(f)
    }

    /// Adds one row (its bytes, newline included) to this frame's.
    pub fn row(&mut self, bytes: &[u8]) {
        self.pending.extend_from_slice(bytes);
        self.rows += 1;
    }

    /// Rows so far.
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// Writes this frame's rows.
    ///
    /// # Errors
    /// A write that failed, naming the file and why (the disk is full, the
    /// size limit); the file is cut back to its last whole row.
    pub fn commit(&mut self) -> Result<()> {
        if self.failed || self.pending.is_empty() {
            self.pending.clear();
            return Ok(());
        }
        match self.file.write_all(&self.pending) {
            Ok(()) => {
                self.whole += self.pending.len() as u64;
                self.pending.clear();
                Ok(())
            }
            Err(e) => {
                self.failed = true;
                self.pending.clear();
                self.cut_back();
                Err(write_error(&self.path, e))
            }
        }
    }

    /// Back to the last whole row, then the closer where it fits (and
    /// where the head is whole: `]` alone is no JSON).
    fn cut_back(&mut self) {
        let _ = self.file.set_len(self.whole);
        let _ = self.file.seek(SeekFrom::Start(self.whole));
        if self.whole == 0 || self.file.write_all(self.closer).is_err() {
            let _ = self.file.set_len(self.whole);
        }
    }

    /// Writes what is left and the closer; the file's path.
    ///
    /// # Errors
    /// As [`RowFile::commit`].
    pub fn finish(mut self) -> Result<PathBuf> {
        self.commit()?;
        if self.failed {
            return Ok(self.path);
        }
        self.file
            .write_all(self.closer)
            .and_then(|_| self.file.flush())
            .map_err(|e| {
                self.cut_back();
                write_error(&self.path, e)
            })?;
        Ok(self.path)
    }

    /// After the run failed elsewhere: this frame's rows are dropped, the
    /// whole ones kept and closed.
    pub fn close_whole(mut self) {
        self.pending.clear();
        if !self.failed {
            let _ = self.file.write_all(self.closer);
        }
    }
}

/// Why a file could take no more: its disk is full.
pub const DISK_FULL: &str = "the disk is full";
/// Why a file could take no more: the process's file size limit.
pub const SIZE_LIMIT: &str = "the file reached the size limit (ulimit -f)";

/// A failed write of `path`, with the cause a user can act on.
pub fn write_error(path: &Path, e: std::io::Error) -> Error {
    let why = match e.raw_os_error() {
        Some(libc::ENOSPC) => DISK_FULL,
        Some(libc::EFBIG) => SIZE_LIMIT,
        Some(libc::EDQUOT) => "the disk quota is used up",
        _ => "writing failed",
    };
    Error::data(
        path,
        format!("could not be written: {why} ({e}); it holds the rows of every frame before"),
    )
}
