//! Reading files that may be hostile: only regular files, never more than a limit that fits
//! their kind. The metadata is checked before the file is opened, so a FIFO (whose open blocks
//! until a writer comes), a device such as `/dev/zero` (endless) or a folder is refused at once.

use std::io::Read;
use std::path::Path;

use crate::error::{Error, Result};

/// Text and JSON files (poses, intrinsics, transforms, COLMAP text models).
pub const MAX_TEXT: u64 = 64 << 20;
/// Encoded images.
pub const MAX_IMAGE: u64 = 512 << 20;
/// COLMAP binary models.
pub const MAX_BINARY: u64 = 1 << 30;

/// The bytes of the regular file `path`, at most `max_bytes` of them; `what` names the kind
/// of file in errors ("image", "transforms file").
pub fn read_regular(path: &Path, max_bytes: u64, what: &str) -> Result<Vec<u8>> {
    let (file, len) = open_regular(path, max_bytes, what)?;
    // The file may grow between the check and the read: read one byte past the limit to see.
    let mut bytes = Vec::with_capacity(len as usize);
    file.take(max_bytes + 1).read_to_end(&mut bytes).map_err(|e| Error::io(path, e))?;
    if bytes.len() as u64 > max_bytes {
        return Err(Error::bad_file(path, format!("{what} grew past the {max_bytes} bytes allowed")));
    }
    Ok(bytes)
}

/// The regular file `path` opened, and its length, where it is at most `max_bytes`; `what`
/// names the kind of file in errors.
pub fn open_regular(path: &Path, max_bytes: u64, what: &str) -> Result<(std::fs::File, u64)> {
    let meta = std::fs::metadata(path).map_err(|e| Error::io(path, e))?;
    if !meta.is_file() {
        let kind = if meta.is_dir() { "a folder" } else { "not a regular file" };
        return Err(Error::bad_file(path, format!("{what} is {kind}")));
    }
    if meta.len() > max_bytes {
        return Err(Error::bad_file(
            path,
            format!("{what} is {} bytes, more than the {max_bytes} allowed", meta.len()),
        ));
    }
    let file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    Ok((file, meta.len()))
}

/// `read_regular` for UTF-8 text.
pub fn read_regular_to_string(path: &Path, max_bytes: u64, what: &str) -> Result<String> {
    String::from_utf8(read_regular(path, max_bytes, what)?)
        .map_err(|e| Error::bad_file(path, format!("{what} is not UTF-8 text: {e}")))
}
