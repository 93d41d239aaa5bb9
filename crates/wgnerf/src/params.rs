//! The parameter store: one flat f32 vector per model (and the gradient and Adam moments in
//! the same layout), cut into named ranges — hash tables, each MLP's weights and biases — that
//! the kernels address by offset and checkpoints store section by section.

use serde::{Deserialize, Serialize};

/// A named tensor inside a range: its shape and offset in the whole parameter vector.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Tensor {
    pub name: String,
    pub shape: Vec<u32>,
    pub offset: u32,
}

/// A contiguous range of the parameter vector owned by one part of the model.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct ParamRange {
    pub name: String,
    pub offset: u32,
    pub len: u32,
    pub tensors: Vec<Tensor>,
}

impl ParamRange {
    pub fn end(&self) -> u32 {
        self.offset + self.len
    }

    /// `[offset, end)` as a slice range.
    pub fn span(&self) -> std::ops::Range<usize> {
        self.offset as usize..self.end() as usize
    }
}

/// Ranges laid end to end, in the order parts are added.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct ParamLayout {
    pub ranges: Vec<ParamRange>,
}

impl ParamLayout {
    /// Appends a range of `len` values; `tensors` gives (name, shape, offset within the range).
    pub fn push(&mut self, name: &str, len: u32, tensors: Vec<(String, Vec<u32>, u32)>) -> ParamRange {
        let offset = self.len();
        let range = ParamRange {
            name: name.to_string(),
            offset,
            len,
            tensors: tensors
                .into_iter()
                .map(|(n, shape, off)| Tensor { name: format!("{name}/{n}"), shape, offset: offset + off })
                .collect(),
        };
        self.ranges.push(range.clone());
        range
    }

    /// Total parameters.
    pub fn len(&self) -> u32 {
        self.ranges.last().map_or(0, |r| r.end())
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    pub fn range(&self, name: &str) -> Option<&ParamRange> {
        self.ranges.iter().find(|r| r.name == name)
    }
}
