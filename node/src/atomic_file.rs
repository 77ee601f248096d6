//! Whole-file writes a crash cannot tear: the bytes go to a temporary file beside the
//! target, which is synced and then renamed over it, so a reader finds the old file or
//! the new one, never half of one.

use std::io::Write as _;
use std::path::Path;

use crate::NodeError;

/// Writes `bytes` to `path` through `path` with extension `tmp_ext`.
///
/// # Errors
/// `Io` naming `path` if any step fails.
pub(crate) fn write(path: &Path, tmp_ext: &str, bytes: &[u8]) -> Result<(), NodeError> {
    let io = |e: std::io::Error| NodeError::Io {
        context: format!("writing {}", path.display()),
        source: e,
    };
    let tmp = path.with_extension(tmp_ext);
    {
        let mut f = std::fs::File::create(&tmp).map_err(io)?;
        f.write_all(bytes).map_err(io)?;
        f.sync_all().map_err(io)?;
    }
    std::fs::rename(&tmp, path).map_err(io)
}
