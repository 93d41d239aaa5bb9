//! Blender (NeRF-synthetic): `transforms_{train,val,test}.json`, parsed as instant-ngp's
//! files are, with the synthetic scenes' conventional bounds (2, 6) and no scene box.

use std::path::Path;

use super::ngp::{read_transforms, views, Images};
use super::{Dataset, Names, Outside, Pixels, Split, SYNTHETIC_BOUNDS};
use crate::error::{Error, Result};

/// The split files, train's first: a folder with any of them is in the Blender layout.
pub(super) const SPLIT_FILES: [&str; 3] =
    ["transforms_train.json", "transforms_val.json", "transforms_test.json"];

pub(super) fn load(root: &Path, pixels: Pixels) -> Result<Dataset> {
    let mut ds =
        Dataset::empty(root, &format!("Blender convention ({}, {})", SYNTHETIC_BOUNDS.0, SYNTHETIC_BOUNDS.1));
    let mut images = Images { pixels, first_size: None };
    let mut outside = Outside::new(root);
    let mut found = false;
    for (split, file) in [Split::Train, Split::Val, Split::Test].into_iter().zip(SPLIT_FILES) {
        let path = root.join(file);
        if !path.exists() {
            continue;
        }
        found = true;
        let t = read_transforms(&path)?;
        // Names are unique within a split: the original names its frames r_0... in each.
        let mut names = Names::default();
        for v in views(root, &path, &t, split, &mut images, &mut names, &mut outside)? {
            ds.push(split, v);
        }
    }
    if !found {
        return Err(Error::bad_file(
            root.join(SPLIT_FILES[0]),
            "missing (the Blender layout needs a split file)",
        ));
    }
    outside.report(&mut ds);
    Ok(ds)
}
