//! Blender (NeRF-synthetic): `transforms_{train,val,test}.json`, parsed as instant-ngp's
//! files are, with the synthetic scenes' conventional bounds (2, 6) and no scene box.

use std::path::Path;

use super::ngp::{read_transforms, views};
use super::{Dataset, Names, Outside, Split};
use crate::error::{Error, Result};

pub(super) fn load(root: &Path) -> Result<Dataset> {
    let mut ds = Dataset::empty(root, "Blender convention (2, 6)");
    let mut size = None;
    let mut names = Names::default();
    let mut outside = Outside::new(root);
    for (split, file) in [
        (Split::Train, "transforms_train.json"),
        (Split::Val, "transforms_val.json"),
        (Split::Test, "transforms_test.json"),
    ] {
        let path = root.join(file);
        if !path.exists() {
            if split == Split::Train {
                return Err(Error::bad_file(&path, "missing (the Blender layout needs it)"));
            }
            continue;
        }
        let t = read_transforms(&path)?;
        for v in views(root, &path, &t, split, &mut size, &mut names, &mut outside)? {
            ds.push(split, v);
        }
    }
    outside.report(&mut ds);
    Ok(ds)
}
