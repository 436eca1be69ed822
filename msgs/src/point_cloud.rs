//! A validated, zero-copy view over the points of a `sensor_msgs/PointCloud2`.
//!
//! [`PointCloud2::view`] checks the layout once (sizes, byte order, data length); a
//! [`FieldReader`] then reads one channel of every point straight out of `data`, unaligned
//! (the Livox layout has an f64 at offset 18), with no per-point validation left to do.
use std::marker::PhantomData;

use crate::types::sensor_msgs::{PointCloud2, PointField};

/// Why a cloud's layout cannot be read as asked.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum PointCloudError {
    /// No field of that name.
    #[error("point cloud has no field `{name}` (fields: {available})")]
    MissingField {
        /// Field asked for.
        name: String,
        /// Comma-separated names present.
        available: String,
    },
    /// The field exists with another datatype.
    #[error(
        "field `{name}` has datatype {found} ({found_name}), expected {expected} ({expected_name})"
    )]
    WrongDatatype {
        /// Field name.
        name: String,
        /// Datatype in the message.
        found: u8,
        /// Its name.
        found_name: &'static str,
        /// Datatype asked for.
        expected: u8,
        /// Its name.
        expected_name: &'static str,
    },
    /// A field's datatype is not one of PointField's constants.
    #[error("field `{name}` has unknown datatype {datatype}")]
    UnknownDatatype {
        /// Field name.
        name: String,
        /// The datatype value.
        datatype: u8,
    },
    /// `data` is shorter than the header says.
    #[error("cloud data is {len} bytes, but {height} rows × row_step {row_step} need {needed} (width {width} × point_step {point_step})")]
    DataTooShort {
        /// Bytes in `data`.
        len: usize,
        /// Bytes needed.
        needed: usize,
        /// Declared width.
        width: u32,
        /// Declared height.
        height: u32,
        /// Declared point_step.
        point_step: u32,
        /// Declared row_step.
        row_step: u32,
    },
    /// A row cannot hold `width` points.
    #[error("row_step {row_step} is smaller than width {width} × point_step {point_step}")]
    RowStepTooSmall {
        /// Declared row_step.
        row_step: u32,
        /// Declared width.
        width: u32,
        /// Declared point_step.
        point_step: u32,
    },
    /// Big-endian point data (no sensor Phantom supports sends it).
    #[error(
        "point data is big-endian (is_bigendian = true); only little-endian clouds are supported"
    )]
    BigEndian,
    /// A field does not fit inside one point.
    #[error(
        "field `{name}` at offset {offset} with {size} bytes overruns point_step {point_step}"
    )]
    FieldOverrunsPointStep {
        /// Field name.
        name: String,
        /// Its offset.
        offset: u32,
        /// Its size in bytes (element size × count).
        size: u64,
        /// Declared point_step.
        point_step: u32,
    },
}

fn datatype_name(datatype: u8) -> &'static str {
    match datatype {
        PointField::INT8 => "INT8",
        PointField::UINT8 => "UINT8",
        PointField::INT16 => "INT16",
        PointField::UINT16 => "UINT16",
        PointField::INT32 => "INT32",
        PointField::UINT32 => "UINT32",
        PointField::FLOAT32 => "FLOAT32",
        PointField::FLOAT64 => "FLOAT64",
        _ => "unknown",
    }
}

/// A scalar type a PointField can hold.
pub trait PointScalar: Copy + 'static {
    /// The PointField datatype constant.
    const DATATYPE: u8;
    /// Size in bytes.
    const SIZE: usize;
    /// Reads one little-endian value from exactly `SIZE` bytes.
    fn read_le(bytes: &[u8]) -> Self;
}

macro_rules! scalar {
    ($t:ty, $dt:expr) => {
        impl PointScalar for $t {
            const DATATYPE: u8 = $dt;
            const SIZE: usize = std::mem::size_of::<$t>();
            #[inline(always)]
            fn read_le(bytes: &[u8]) -> Self {
                let mut raw = [0u8; std::mem::size_of::<$t>()];
                raw.copy_from_slice(bytes);
                <$t>::from_le_bytes(raw)
            }
        }
    };
}
scalar!(i8, PointField::INT8);
scalar!(u8, PointField::UINT8);
scalar!(i16, PointField::INT16);
scalar!(u16, PointField::UINT16);
scalar!(i32, PointField::INT32);
scalar!(u32, PointField::UINT32);
scalar!(f32, PointField::FLOAT32);
scalar!(f64, PointField::FLOAT64);

/// The validated layout of a cloud, borrowing its data.
#[derive(Debug, Clone, Copy)]
pub struct PointCloudView<'a> {
    fields: &'a [PointField],
    data: &'a [u8],
    width: usize,
    height: usize,
    point_step: usize,
    row_step: usize,
}

impl PointCloud2 {
    /// Validates the layout and returns a view over the points.
    pub fn view(&self) -> Result<PointCloudView<'_>, PointCloudError> {
        PointCloudView::new(self)
    }
}

impl<'a> PointCloudView<'a> {
    /// Validates `cloud`: little-endian, every field inside `point_step`, rows that hold
    /// `width` points, and `data` long enough for `height` rows.
    pub fn new(cloud: &'a PointCloud2) -> Result<Self, PointCloudError> {
        if cloud.is_bigendian {
            return Err(PointCloudError::BigEndian);
        }
        for f in &cloud.fields {
            let elem = PointField::datatype_size(f.datatype).ok_or_else(|| {
                PointCloudError::UnknownDatatype {
                    name: f.name.clone(),
                    datatype: f.datatype,
                }
            })?;
            let size = elem as u64 * u64::from(f.count.max(1));
            if u64::from(f.offset) + size > u64::from(cloud.point_step) {
                return Err(PointCloudError::FieldOverrunsPointStep {
                    name: f.name.clone(),
                    offset: f.offset,
                    size,
                    point_step: cloud.point_step,
                });
            }
        }
        let row_bytes = u64::from(cloud.width) * u64::from(cloud.point_step);
        if cloud.height > 1 && u64::from(cloud.row_step) < row_bytes {
            return Err(PointCloudError::RowStepTooSmall {
                row_step: cloud.row_step,
                width: cloud.width,
                point_step: cloud.point_step,
            });
        }
        // The last row only needs its points, not its trailing padding.
        let row_step = u64::from(cloud.row_step).max(row_bytes);
        let needed = match cloud.height {
            0 => 0,
            h => (u64::from(h) - 1) * row_step + row_bytes,
        };
        if (cloud.data.len() as u64) < needed {
            return Err(PointCloudError::DataTooShort {
                len: cloud.data.len(),
                needed: usize::try_from(needed).unwrap_or(usize::MAX),
                width: cloud.width,
                height: cloud.height,
                point_step: cloud.point_step,
                row_step: cloud.row_step,
            });
        }
        Ok(Self {
            fields: &cloud.fields,
            data: &cloud.data,
            width: cloud.width as usize,
            height: cloud.height as usize,
            point_step: cloud.point_step as usize,
            row_step: row_step as usize,
        })
    }

    /// Number of points (`width × height`).
    pub fn len(&self) -> usize {
        self.width * self.height
    }

    /// True for a cloud without points.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Points per row.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Rows.
    pub fn height(&self) -> usize {
        self.height
    }

    /// Bytes per point.
    pub fn point_step(&self) -> usize {
        self.point_step
    }

    /// Bytes per row (at least `width × point_step`).
    pub fn row_step(&self) -> usize {
        self.row_step
    }

    /// The cloud's fields.
    pub fn fields(&self) -> &'a [PointField] {
        self.fields
    }

    /// The field called `name`, if any.
    pub fn find(&self, name: &str) -> Option<&'a PointField> {
        self.fields.iter().find(|f| f.name == name)
    }

    /// A reader of channel `name` as `T`; errors name a missing field or a wrong datatype.
    pub fn field<T: PointScalar>(&self, name: &str) -> Result<FieldReader<'a, T>, PointCloudError> {
        let f = self
            .find(name)
            .ok_or_else(|| PointCloudError::MissingField {
                name: name.to_owned(),
                available: self
                    .fields
                    .iter()
                    .map(|f| f.name.as_str())
                    .collect::<Vec<_>>()
                    .join(", "),
            })?;
        if f.datatype != T::DATATYPE {
            return Err(PointCloudError::WrongDatatype {
                name: name.to_owned(),
                found: f.datatype,
                found_name: datatype_name(f.datatype),
                expected: T::DATATYPE,
                expected_name: datatype_name(T::DATATYPE),
            });
        }
        Ok(FieldReader {
            view: *self,
            offset: f.offset as usize,
            _t: PhantomData,
        })
    }

    /// Bytes of point `i` (row-major), `point_step` long; `None` past the end.
    pub fn point_bytes(&self, i: usize) -> Option<&'a [u8]> {
        if i >= self.len() {
            return None;
        }
        let start = (i / self.width) * self.row_step + (i % self.width) * self.point_step;
        self.data.get(start..start + self.point_step)
    }

    /// Calls `f` with the bytes of every point, in order. Rows are contiguous when
    /// `row_step == width × point_step`, and then this is one `chunks_exact` pass.
    #[inline]
    pub fn for_each_point(&self, mut f: impl FnMut(&'a [u8])) {
        if self.point_step == 0 {
            return;
        }
        let row_bytes = self.width * self.point_step;
        for r in 0..self.height {
            let start = r * self.row_step;
            let row = &self.data[start..start + row_bytes];
            row.chunks_exact(self.point_step).for_each(&mut f);
        }
    }

    /// Readers for `x`, `y`, `z` as f32 (the common case for lidar clouds).
    pub fn xyz(&self) -> Result<XyzReader<'a>, PointCloudError> {
        Ok(XyzReader {
            x: self.field("x")?,
            y: self.field("y")?,
            z: self.field("z")?,
        })
    }
}

/// Reads one channel of every point of a validated cloud.
#[derive(Debug, Clone, Copy)]
pub struct FieldReader<'a, T> {
    view: PointCloudView<'a>,
    offset: usize,
    _t: PhantomData<T>,
}

impl<'a, T: PointScalar> FieldReader<'a, T> {
    /// The value at point `i`, `None` past the end.
    #[inline]
    pub fn get(&self, i: usize) -> Option<T> {
        let p = self.view.point_bytes(i)?;
        Some(T::read_le(&p[self.offset..self.offset + T::SIZE]))
    }

    /// Reads the value out of one point's bytes (from [`PointCloudView::for_each_point`]).
    #[inline(always)]
    pub fn read(&self, point: &[u8]) -> T {
        T::read_le(&point[self.offset..self.offset + T::SIZE])
    }

    /// Every value, in point order.
    pub fn iter(&self) -> impl Iterator<Item = T> + 'a {
        let reader = *self;
        (0..self.view.len()).filter_map(move |i| reader.get(i))
    }
}

/// Reads `x`, `y`, `z` together.
#[derive(Debug, Clone, Copy)]
pub struct XyzReader<'a> {
    x: FieldReader<'a, f32>,
    y: FieldReader<'a, f32>,
    z: FieldReader<'a, f32>,
}

impl<'a> XyzReader<'a> {
    /// `[x, y, z]` from one point's bytes.
    #[inline(always)]
    pub fn read(&self, point: &[u8]) -> [f32; 3] {
        [self.x.read(point), self.y.read(point), self.z.read(point)]
    }

    /// Calls `f` with every point's `[x, y, z]`, in order.
    #[inline]
    pub fn for_each(&self, mut f: impl FnMut([f32; 3])) {
        let r = *self;
        self.x.view.for_each_point(|p| f(r.read(p)));
    }
}
