//! Chain description: segments (each carried by one sensor) and the joints between them.
//!
//! This is the no_std, fixed-capacity form of the chain file of `FORMATS.md` §3. A front end
//! (imu-io parses the TOML) fills a [`ChainBuilder`] item by item and calls
//! [`ChainBuilder::build`], which resolves the names and checks the structure. Every error names
//! the item (its kind, its 0-based position in the order it was added, and its name) and the
//! offending field, so a parser can point at the TOML entry.
//!
//! Frames and conventions:
//! - Every segment has a frame. Its origin is the segment's proximal joint (for the root: the
//!   world origin); `offset_m` (or `length_m`, see [`SegmentDef`]) is the vector from that origin
//!   to the segment's distal end, where child joints attach, in the segment frame.
//! - `mount` rotates vectors from the sensor frame into the segment frame (Hamilton, `[w, x, y, z]`).
//!   Absent = identity (sensor axes are the segment axes).
//! - A hinge axis is a unit vector in the child segment frame. Absent = to be estimated.
//! - A joint's rotation `R_pc` maps child-segment vectors into the parent-segment frame.
//! - The first segment added is the root. Segments no joint names as a child are roots of their
//!   own sub-chain (in particular, a chain with segments and no joints is a set of independent
//!   sensors).
//!
//! ```
//! use imu_core::chain::{ChainBuilder, JointDef, JointKind, SegmentDef};
//! let mut b = ChainBuilder::new();
//! b.add_segment(&SegmentDef::new("upper_arm", "seg2"))?;
//! b.add_segment(&SegmentDef::new("forearm", "seg3").length_m(0.30))?;
//! b.add_joint(&JointDef::new("elbow", "upper_arm", "forearm",
//!     JointKind::Hinge { axis: Some([1.0, 0.0, 0.0]) }))?;
//! let chain = b.build()?;
//! assert_eq!(chain.segment_count(), 2);
//! assert_eq!(chain.joint(0).unwrap().child, 1);
//! # Ok::<(), imu_core::chain::ChainError>(())
//! ```

use core::fmt;

use nalgebra::{Quaternion, UnitQuaternion, Vector3};

/// Maximum number of segments (links) in a chain: the master's module limit.
pub const MAX_LINKS: usize = 32;

/// Maximum length in bytes of a segment, sensor or joint name.
pub const NAME_CAP: usize = 32;

/// A fixed-capacity name (segment, sensor prefix or joint).
pub type Name = heapless::String<NAME_CAP>;

/// Accepted deviation of a mount quaternion's norm from 1 (it is then normalised).
pub const UNIT_QUAT_TOLERANCE: f32 = 1e-3;

/// Axis vectors shorter than this are rejected as zero.
pub const MIN_AXIS_NORM: f32 = 1e-6;

/// Which estimator a joint uses. Selected per joint in the chain (or by the tracker's default).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum JointMethod {
    /// The thesis's differential method: integrate the difference of the two sensors' rates
    /// (planar about the hinge axis, or 3-D on SO(3) for spherical joints).
    Thesis,
    /// Relative orientation of the two segments from each sensor's own orientation filter.
    Orientation,
    /// Joint estimator that uses the hinge constraint between the two segments.
    Constrained,
    /// Hinge: the differential method's angle corrected slowly toward the drift-free
    /// constrained estimate (complementary filter; see the tracker docs). Spherical joints run
    /// the differential method.
    Fused,
    /// The best available method for the joint kind (the tracker decides; see its docs).
    #[default]
    Best,
}

impl JointMethod {
    /// Parses the chain-file spelling: `"thesis"`, `"orientation"`, `"constrained"`, `"fused"`,
    /// `"best"`.
    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "thesis" => Some(Self::Thesis),
            "orientation" => Some(Self::Orientation),
            "constrained" => Some(Self::Constrained),
            "fused" => Some(Self::Fused),
            "best" => Some(Self::Best),
            _ => None,
        }
    }

    /// The chain-file spelling.
    pub const fn as_str(self) -> &'static str {
        match self {
            Self::Thesis => "thesis",
            Self::Orientation => "orientation",
            Self::Constrained => "constrained",
            Self::Fused => "fused",
            Self::Best => "best",
        }
    }
}

/// The kind of a joint as written in the chain file.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum JointKind {
    /// One rotational degree of freedom about `axis` (child segment frame; need not be unit
    /// length, must not be zero). `None` = unknown, to be estimated.
    Hinge {
        /// Rotation axis in the child segment frame, or `None` when it is to be estimated.
        axis: Option<[f32; 3]>,
    },
    /// Three rotational degrees of freedom (the thesis's "origin"), reported as Z-Y-X
    /// roll-pitch-yaw.
    Spherical,
}

impl JointKind {
    /// The chain-file spelling of the kind: `"hinge"` or `"spherical"`.
    pub const fn as_str(&self) -> &'static str {
        match self {
            Self::Hinge { .. } => "hinge",
            Self::Spherical => "spherical",
        }
    }
}

/// One segment as the caller describes it (names borrowed; see [`ChainBuilder::add_segment`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SegmentDef<'a> {
    /// Segment name (unique, 1..=[`NAME_CAP`] bytes).
    pub name: &'a str,
    /// Column prefix of the sensor that carries the segment (unique, 1..=[`NAME_CAP`] bytes).
    pub sensor: &'a str,
    /// Sensor → segment rotation `[w, x, y, z]` (unit norm within [`UNIT_QUAT_TOLERANCE`]).
    pub mount: Option<[f32; 4]>,
    /// Segment length in metres (≥ 0). Without `offset_m` it places the distal end at
    /// `[0, 0, length_m]` in the segment frame.
    pub length_m: Option<f32>,
    /// Vector from the segment origin to its distal end, metres, segment frame. Takes precedence
    /// over `length_m`.
    pub offset_m: Option<[f32; 3]>,
}

impl<'a> SegmentDef<'a> {
    /// A segment with identity mount and no geometry.
    pub const fn new(name: &'a str, sensor: &'a str) -> Self {
        Self {
            name,
            sensor,
            mount: None,
            length_m: None,
            offset_m: None,
        }
    }

    /// Sets the sensor → segment rotation `[w, x, y, z]`.
    #[must_use]
    pub const fn mount(mut self, q_wxyz: [f32; 4]) -> Self {
        self.mount = Some(q_wxyz);
        self
    }

    /// Sets the segment length in metres.
    #[must_use]
    pub const fn length_m(mut self, length_m: f32) -> Self {
        self.length_m = Some(length_m);
        self
    }

    /// Sets the origin → distal-end vector in metres (segment frame).
    #[must_use]
    pub const fn offset_m(mut self, offset_m: [f32; 3]) -> Self {
        self.offset_m = Some(offset_m);
        self
    }
}

/// One joint as the caller describes it (names borrowed; see [`ChainBuilder::add_joint`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointDef<'a> {
    /// Joint name (unique among joints, 1..=[`NAME_CAP`] bytes).
    pub name: &'a str,
    /// Name of the parent segment.
    pub parent: &'a str,
    /// Name of the child segment.
    pub child: &'a str,
    /// Hinge or spherical.
    pub kind: JointKind,
    /// Estimator for this joint; `None` = the tracker's default.
    pub method: Option<JointMethod>,
}

impl<'a> JointDef<'a> {
    /// A joint with the tracker's default method.
    pub const fn new(name: &'a str, parent: &'a str, child: &'a str, kind: JointKind) -> Self {
        Self {
            name,
            parent,
            child,
            kind,
            method: None,
        }
    }

    /// Chooses the estimator for this joint.
    #[must_use]
    pub const fn method(mut self, method: JointMethod) -> Self {
        self.method = Some(method);
        self
    }
}

/// A validated segment.
#[derive(Debug, Clone, PartialEq)]
pub struct Segment {
    /// Segment name.
    pub name: Name,
    /// Sensor column prefix.
    pub sensor: Name,
    /// Sensor → segment rotation (identity when the chain file has no `mount`).
    pub mount: UnitQuaternion<f32>,
    /// Whether `mount` was given in the chain (false = assumed identity).
    pub mount_declared: bool,
    /// Origin → distal end, metres, segment frame (zero when no geometry was given).
    pub offset_m: Vector3<f32>,
    /// Whether the segment had `length` or `offset` in the chain.
    pub geometry_declared: bool,
}

/// A validated joint's kind, with the axis normalised.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Kind {
    /// One DOF about a unit axis in the child segment frame (`None` = to be estimated).
    Hinge {
        /// Unit axis in the child segment frame, if declared.
        axis: Option<Vector3<f32>>,
    },
    /// Three DOF, Z-Y-X roll-pitch-yaw.
    Spherical,
}

/// A validated joint: indices into the chain's segments.
#[derive(Debug, Clone, PartialEq)]
pub struct Joint {
    /// Joint name.
    pub name: Name,
    /// Index of the parent segment.
    pub parent: usize,
    /// Index of the child segment.
    pub child: usize,
    /// Hinge or spherical.
    pub kind: Kind,
    /// Method chosen in the chain file, `None` = the tracker's default.
    pub method: Option<JointMethod>,
}

/// What kind of item an error refers to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ItemKind {
    /// A `[[segment]]`.
    Segment,
    /// A `[[joint]]`.
    Joint,
}

impl fmt::Display for ItemKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::Segment => "segment",
            Self::Joint => "joint",
        })
    }
}

/// An error in a chain description. `index` is the item's 0-based position in the order it was
/// added (the order of the `[[segment]]` / `[[joint]]` tables in the chain file).
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum ChainError {
    /// The chain has no segments.
    NoSegments,
    /// More than [`MAX_LINKS`] segments (or joints).
    TooManyLinks {
        /// Segment or joint.
        item: ItemKind,
        /// Index of the first item over the limit.
        index: usize,
        /// The limit.
        max: usize,
    },
    /// A name field is empty.
    EmptyName {
        /// Segment or joint.
        item: ItemKind,
        /// Item index.
        index: usize,
        /// Which field (`"name"`, `"sensor"`, `"parent"`, `"child"`).
        field: &'static str,
    },
    /// A name is longer than [`NAME_CAP`] bytes.
    NameTooLong {
        /// Segment or joint.
        item: ItemKind,
        /// Item index.
        index: usize,
        /// Which field.
        field: &'static str,
        /// Length in bytes.
        len: usize,
        /// The limit.
        max: usize,
    },
    /// Two items of the same kind share a name (or two segments share a sensor).
    DuplicateName {
        /// Segment or joint.
        item: ItemKind,
        /// `"name"` or `"sensor"`.
        field: &'static str,
        /// The repeated name.
        name: Name,
        /// Index of the first item with it.
        first: usize,
        /// Index of the second.
        second: usize,
    },
    /// A joint names a segment that does not exist.
    UnknownSegment {
        /// Joint index.
        joint_index: usize,
        /// Joint name.
        joint: Name,
        /// `"parent"` or `"child"`.
        field: &'static str,
        /// The unknown segment name.
        segment: Name,
    },
    /// A segment is the child of two joints.
    MultipleParents {
        /// The segment.
        segment: Name,
        /// The first joint naming it as child.
        first_joint: Name,
        /// The second joint naming it as child.
        second_joint: Name,
    },
    /// The root segment (the first) is the child of a joint.
    RootHasParent {
        /// The root segment.
        segment: Name,
        /// The joint naming it as child.
        joint: Name,
    },
    /// The joints form a cycle (including a joint whose parent is its child).
    Cycle {
        /// A joint on the cycle.
        joint: Name,
        /// A segment on the cycle.
        segment: Name,
    },
    /// A hinge axis is (numerically) zero.
    ZeroAxis {
        /// Joint index.
        index: usize,
        /// Joint name.
        joint: Name,
        /// The axis as given.
        axis: [f32; 3],
    },
    /// A mount quaternion's norm is not 1 (within [`UNIT_QUAT_TOLERANCE`]).
    NonUnitQuaternion {
        /// Segment index.
        index: usize,
        /// Segment name.
        segment: Name,
        /// Its norm.
        norm: f32,
    },
    /// A numeric field is NaN or infinite, or a length is negative.
    BadNumber {
        /// Segment or joint.
        item: ItemKind,
        /// Item index.
        index: usize,
        /// Item name.
        name: Name,
        /// Which field (`"mount"`, `"length"`, `"offset"`, `"axis"`).
        field: &'static str,
    },
    /// A joint asks for a method that this build cannot run for its kind.
    MethodUnavailable {
        /// Joint name.
        joint: Name,
        /// The method's chain-file spelling.
        method: &'static str,
    },
    /// A tracker configuration field is out of range.
    InvalidConfig {
        /// The field.
        field: &'static str,
    },
}

impl fmt::Display for ChainError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::NoSegments => f.write_str("chain has no segments"),
            Self::TooManyLinks { item, index, max } => {
                write!(f, "{item} #{index}: too many {item}s (the limit is {max})")
            }
            Self::EmptyName { item, index, field } => {
                write!(f, "{item} #{index}: field `{field}` is empty")
            }
            Self::NameTooLong {
                item,
                index,
                field,
                len,
                max,
            } => {
                write!(
                    f,
                    "{item} #{index}: field `{field}` is {len} bytes long (max {max})"
                )
            }
            Self::DuplicateName {
                item,
                field,
                name,
                first,
                second,
            } => write!(
                f,
                "{item} #{second}: {field} `{name}` is already used by {item} #{first}"
            ),
            Self::UnknownSegment {
                joint_index,
                joint,
                field,
                segment,
            } => write!(
                f,
                "joint #{joint_index} `{joint}`: {field} `{segment}` is not a segment of the chain"
            ),
            Self::MultipleParents {
                segment,
                first_joint,
                second_joint,
            } => write!(
                f,
                "segment `{segment}` is the child of two joints: `{first_joint}` and `{second_joint}`"
            ),
            Self::RootHasParent { segment, joint } => write!(
                f,
                "segment `{segment}` is the root (first segment) but joint `{joint}` names it as child"
            ),
            Self::Cycle { joint, segment } => {
                write!(
                    f,
                    "joint `{joint}` closes a cycle through segment `{segment}`"
                )
            }
            Self::ZeroAxis { index, joint, axis } => write!(
                f,
                "joint #{index} `{joint}`: hinge axis [{}, {}, {}] is zero",
                axis[0], axis[1], axis[2]
            ),
            Self::NonUnitQuaternion {
                index,
                segment,
                norm,
            } => write!(
                f,
                "segment #{index} `{segment}`: mount quaternion has norm {norm}, expected 1"
            ),
            Self::BadNumber {
                item,
                index,
                name,
                field,
            } => write!(
                f,
                "{item} #{index} `{name}`: field `{field}` is not a finite (non-negative) number"
            ),
            Self::MethodUnavailable { joint, method } => write!(
                f,
                "joint `{joint}`: method `{method}` is not available for this joint in this build"
            ),
            Self::InvalidConfig { field } => {
                write!(f, "tracker configuration: `{field}` is out of range")
            }
        }
    }
}

impl core::error::Error for ChainError {}

/// Copies `s` into a [`Name`], checking emptiness and length.
fn make_name(
    s: &str,
    item: ItemKind,
    index: usize,
    field: &'static str,
) -> Result<Name, ChainError> {
    if s.is_empty() {
        return Err(ChainError::EmptyName { item, index, field });
    }
    Name::try_from(s).map_err(|_| ChainError::NameTooLong {
        item,
        index,
        field,
        len: s.len(),
        max: NAME_CAP,
    })
}

#[derive(Debug, Clone)]
struct PendingJoint {
    name: Name,
    parent: Name,
    child: Name,
    kind: Kind,
    method: Option<JointMethod>,
}

/// Collects segments and joints, then validates them into a [`ChainSpec`].
///
/// Item-local checks (names, numbers, quaternion norm, zero axis, capacity, duplicates) happen in
/// `add_*`; structural checks (unknown names, parents, cycles) in [`build`](Self::build), so
/// joints and segments may be added in any order.
#[derive(Debug, Clone, Default)]
pub struct ChainBuilder {
    segments: heapless::Vec<Segment, MAX_LINKS>,
    joints: heapless::Vec<PendingJoint, MAX_LINKS>,
}

impl ChainBuilder {
    /// An empty builder.
    pub const fn new() -> Self {
        Self {
            segments: heapless::Vec::new(),
            joints: heapless::Vec::new(),
        }
    }

    /// Adds a segment (its index is the number of segments added before it).
    pub fn add_segment(&mut self, def: &SegmentDef<'_>) -> Result<(), ChainError> {
        let index = self.segments.len();
        let item = ItemKind::Segment;
        if index >= MAX_LINKS {
            return Err(ChainError::TooManyLinks {
                item,
                index,
                max: MAX_LINKS,
            });
        }
        let name = make_name(def.name, item, index, "name")?;
        let sensor = make_name(def.sensor, item, index, "sensor")?;
        for (i, s) in self.segments.iter().enumerate() {
            if s.name == name {
                return Err(ChainError::DuplicateName {
                    item,
                    field: "name",
                    name,
                    first: i,
                    second: index,
                });
            }
            if s.sensor == sensor {
                return Err(ChainError::DuplicateName {
                    item,
                    field: "sensor",
                    name: sensor,
                    first: i,
                    second: index,
                });
            }
        }
        let bad = |field| ChainError::BadNumber {
            item,
            index,
            name: name.clone(),
            field,
        };
        let (mount, mount_declared) = match def.mount {
            None => (UnitQuaternion::identity(), false),
            Some(q) => {
                if q.iter().any(|v| !v.is_finite()) {
                    return Err(bad("mount"));
                }
                let quat = Quaternion::new(q[0], q[1], q[2], q[3]);
                let norm = quat.norm();
                if (norm - 1.0).abs() > UNIT_QUAT_TOLERANCE {
                    return Err(ChainError::NonUnitQuaternion {
                        index,
                        segment: name,
                        norm,
                    });
                }
                (UnitQuaternion::from_quaternion(quat), true)
            }
        };
        let offset_m = match (def.offset_m, def.length_m) {
            (Some(o), _) => {
                if o.iter().any(|v| !v.is_finite()) {
                    return Err(bad("offset"));
                }
                if let Some(l) = def.length_m
                    && !(l.is_finite() && l >= 0.0)
                {
                    return Err(bad("length"));
                }
                Some(Vector3::from(o))
            }
            (None, Some(l)) => {
                if !(l.is_finite() && l >= 0.0) {
                    return Err(bad("length"));
                }
                Some(Vector3::new(0.0, 0.0, l))
            }
            (None, None) => None,
        };
        let seg = Segment {
            name,
            sensor,
            mount,
            mount_declared,
            offset_m: offset_m.unwrap_or_else(Vector3::zeros),
            geometry_declared: offset_m.is_some(),
        };
        // Capacity was checked above, so this cannot fail; map anyway rather than unwrap.
        self.segments
            .push(seg)
            .map_err(|_| ChainError::TooManyLinks {
                item,
                index,
                max: MAX_LINKS,
            })
    }

    /// Adds a joint (its index is the number of joints added before it).
    pub fn add_joint(&mut self, def: &JointDef<'_>) -> Result<(), ChainError> {
        let index = self.joints.len();
        let item = ItemKind::Joint;
        if index >= MAX_LINKS {
            return Err(ChainError::TooManyLinks {
                item,
                index,
                max: MAX_LINKS,
            });
        }
        let name = make_name(def.name, item, index, "name")?;
        let parent = make_name(def.parent, item, index, "parent")?;
        let child = make_name(def.child, item, index, "child")?;
        if let Some(first) = self.joints.iter().position(|j| j.name == name) {
            return Err(ChainError::DuplicateName {
                item,
                field: "name",
                name,
                first,
                second: index,
            });
        }
        let kind = match def.kind {
            JointKind::Spherical => Kind::Spherical,
            JointKind::Hinge { axis: None } => Kind::Hinge { axis: None },
            JointKind::Hinge { axis: Some(a) } => {
                if a.iter().any(|v| !v.is_finite()) {
                    return Err(ChainError::BadNumber {
                        item,
                        index,
                        name,
                        field: "axis",
                    });
                }
                let v = Vector3::from(a);
                let n = v.norm();
                if n < MIN_AXIS_NORM {
                    return Err(ChainError::ZeroAxis {
                        index,
                        joint: name,
                        axis: a,
                    });
                }
                Kind::Hinge { axis: Some(v / n) }
            }
        };
        self.joints
            .push(PendingJoint {
                name,
                parent,
                child,
                kind,
                method: def.method,
            })
            .map_err(|_| ChainError::TooManyLinks {
                item,
                index,
                max: MAX_LINKS,
            })
    }

    /// Resolves joint names to segments and checks the structure: every named segment exists,
    /// no segment has two parents, the root has none, and there is no cycle.
    pub fn build(self) -> Result<ChainSpec, ChainError> {
        if self.segments.is_empty() {
            return Err(ChainError::NoSegments);
        }
        let find = |n: &Name| self.segments.iter().position(|s| &s.name == n);
        let mut joints: heapless::Vec<Joint, MAX_LINKS> = heapless::Vec::new();
        let mut parent_joint: [Option<u8>; MAX_LINKS] = [None; MAX_LINKS];
        for (ji, pj) in self.joints.iter().enumerate() {
            let unknown = |field, segment: &Name| ChainError::UnknownSegment {
                joint_index: ji,
                joint: pj.name.clone(),
                field,
                segment: segment.clone(),
            };
            let parent = find(&pj.parent).ok_or_else(|| unknown("parent", &pj.parent))?;
            let child = find(&pj.child).ok_or_else(|| unknown("child", &pj.child))?;
            if parent == child {
                return Err(ChainError::Cycle {
                    joint: pj.name.clone(),
                    segment: pj.child.clone(),
                });
            }
            if child == 0 {
                return Err(ChainError::RootHasParent {
                    segment: pj.child.clone(),
                    joint: pj.name.clone(),
                });
            }
            if let Some(first) = parent_joint[child] {
                return Err(ChainError::MultipleParents {
                    segment: pj.child.clone(),
                    first_joint: self.joints[usize::from(first)].name.clone(),
                    second_joint: pj.name.clone(),
                });
            }
            // ji < MAX_LINKS = 32, fits in u8.
            parent_joint[child] = Some(ji as u8);
            let joint = Joint {
                name: pj.name.clone(),
                parent,
                child,
                kind: pj.kind,
                method: pj.method,
            };
            joints.push(joint).map_err(|_| ChainError::TooManyLinks {
                item: ItemKind::Joint,
                index: ji,
                max: MAX_LINKS,
            })?;
        }
        // Cycle check: walking up from every segment must reach a root within MAX_LINKS steps.
        let n = self.segments.len();
        for start in 0..n {
            let mut seg = start;
            let mut steps = 0;
            while let Some(j) = parent_joint[seg] {
                seg = joints[usize::from(j)].parent;
                steps += 1;
                if steps > n {
                    let joint = &joints[usize::from(j)];
                    return Err(ChainError::Cycle {
                        joint: joint.name.clone(),
                        segment: self.segments[joint.child].name.clone(),
                    });
                }
            }
        }
        // Topological order of joints: by depth of the child (parents before children).
        let mut depth = [0u8; MAX_LINKS];
        for (s, d) in depth.iter_mut().enumerate().take(n) {
            let mut seg = s;
            while let Some(j) = parent_joint[seg] {
                seg = joints[usize::from(j)].parent;
                *d += 1;
            }
        }
        let mut order: heapless::Vec<u8, MAX_LINKS> = heapless::Vec::new();
        for level in 1..=n {
            for (ji, j) in joints.iter().enumerate() {
                if usize::from(depth[j.child]) == level {
                    // At most MAX_LINKS joints: cannot overflow.
                    let _ = order.push(ji as u8);
                }
            }
        }
        Ok(ChainSpec {
            segments: self.segments,
            joints,
            parent_joint,
            order,
        })
    }
}

/// A validated chain: at most [`MAX_LINKS`] segments, a forest of joints rooted at the first
/// segment (and at every other segment that is no joint's child).
#[derive(Debug, Clone, PartialEq)]
pub struct ChainSpec {
    segments: heapless::Vec<Segment, MAX_LINKS>,
    joints: heapless::Vec<Joint, MAX_LINKS>,
    parent_joint: [Option<u8>; MAX_LINKS],
    order: heapless::Vec<u8, MAX_LINKS>,
}

impl ChainSpec {
    /// Independent sensors: one segment per sensor (segment name = sensor name), no joints.
    pub fn independent(sensors: &[&str]) -> Result<Self, ChainError> {
        let mut b = ChainBuilder::new();
        for s in sensors {
            b.add_segment(&SegmentDef::new(s, s))?;
        }
        b.build()
    }

    /// A serial chain of `n` segments `seg0 … seg{n−1}` carried by sensors `s0 …`, joined by
    /// `n − 1` joints `j0 …` of the same `kind` (`j{k}`: `seg{k}` → `seg{k+1}`). For benchmarks,
    /// tests and quick set-ups.
    pub fn serial(n: usize, kind: JointKind) -> Result<Self, ChainError> {
        use core::fmt::Write as _;
        fn name(prefix: &str, k: usize) -> Name {
            let mut s = Name::new();
            // At most "seg" + 2 digits for k < MAX_LINKS: cannot overflow NAME_CAP.
            let _ = write!(s, "{prefix}{k}");
            s
        }
        if n > MAX_LINKS {
            return Err(ChainError::TooManyLinks {
                item: ItemKind::Segment,
                index: MAX_LINKS,
                max: MAX_LINKS,
            });
        }
        let mut b = ChainBuilder::new();
        for k in 0..n {
            b.add_segment(&SegmentDef::new(&name("seg", k), &name("s", k)))?;
        }
        for k in 1..n {
            b.add_joint(&JointDef::new(
                &name("j", k - 1),
                &name("seg", k - 1),
                &name("seg", k),
                kind,
            ))?;
        }
        b.build()
    }

    /// Number of segments (= sensors).
    pub fn segment_count(&self) -> usize {
        self.segments.len()
    }

    /// Number of joints.
    pub fn joint_count(&self) -> usize {
        self.joints.len()
    }

    /// All segments in the order they were added (segment index = sensor index).
    pub fn segments(&self) -> &[Segment] {
        &self.segments
    }

    /// All joints in the order they were added.
    pub fn joints(&self) -> &[Joint] {
        &self.joints
    }

    /// Segment `i`, if it exists.
    pub fn segment(&self, i: usize) -> Option<&Segment> {
        self.segments.get(i)
    }

    /// Joint `j`, if it exists.
    pub fn joint(&self, j: usize) -> Option<&Joint> {
        self.joints.get(j)
    }

    /// Index of the segment with this name.
    pub fn segment_index(&self, name: &str) -> Option<usize> {
        self.segments.iter().position(|s| s.name.as_str() == name)
    }

    /// Index of the segment carried by the sensor with this column prefix.
    pub fn sensor_index(&self, sensor: &str) -> Option<usize> {
        self.segments
            .iter()
            .position(|s| s.sensor.as_str() == sensor)
    }

    /// Index of the joint with this name.
    pub fn joint_index(&self, name: &str) -> Option<usize> {
        self.joints.iter().position(|j| j.name.as_str() == name)
    }

    /// The joint whose child is segment `i` (`None` for a root).
    pub fn parent_joint(&self, i: usize) -> Option<usize> {
        self.parent_joint.get(i).copied().flatten().map(usize::from)
    }

    /// Joint indices ordered so that a joint comes after the joint of its parent segment.
    pub fn joint_order(&self) -> impl Iterator<Item = usize> + '_ {
        self.order.iter().map(|&j| usize::from(j))
    }

    /// Sets hinge joint `j`'s axis (child segment frame; normalised), e.g. after a calibration.
    /// Errors: [`ChainError::BadNumber`] (field `"axis"`) when there is no joint `j`, it is not a
    /// hinge, or the axis is not finite; [`ChainError::ZeroAxis`] for a zero axis.
    pub fn set_hinge_axis(&mut self, j: usize, axis: [f32; 3]) -> Result<(), ChainError> {
        let Some(joint) = self.joints.get_mut(j) else {
            return Err(ChainError::BadNumber {
                item: ItemKind::Joint,
                index: j,
                name: Name::new(),
                field: "axis",
            });
        };
        let bad = |joint: &Joint| ChainError::BadNumber {
            item: ItemKind::Joint,
            index: j,
            name: joint.name.clone(),
            field: "axis",
        };
        if !matches!(joint.kind, Kind::Hinge { .. }) || axis.iter().any(|v| !v.is_finite()) {
            return Err(bad(joint));
        }
        let v = Vector3::from(axis);
        let n = v.norm();
        if n < MIN_AXIS_NORM {
            return Err(ChainError::ZeroAxis {
                index: j,
                joint: joint.name.clone(),
                axis,
            });
        }
        joint.kind = Kind::Hinge { axis: Some(v / n) };
        Ok(())
    }

    /// Whether segment `i` is a root (no parent joint).
    #[inline]
    pub fn is_root(&self, i: usize) -> bool {
        i < self.segments.len() && self.parent_joint[i].is_none()
    }
}
