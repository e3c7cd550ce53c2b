//! Chain description files (`docs/FORMATS.md` §3) → [`imu_core::chain::ChainSpec`].
//!
//! Keys beyond FORMATS.md (all optional):
//! - `[[segment]] offset = [x, y, z]` — origin → distal end in metres, segment frame
//!   (takes precedence over `length`, which means `[0, 0, length]`);
//! - `[[segment]] module = N` — the network module address (0–31) carrying the segment's sensor.
//!   Raw recordings (serial captures, candump logs, MCAP raw channels) name a module's sensor
//!   `m<N>` unless a segment claims module `N`, in which case it takes the segment's `sensor` name;
//! - `[[joint]] method = "thesis" | "orientation" | "constrained" | "fused" | "best"` — estimator per joint;
//! - `[[segment]] rigid_with = "NAME"` — this segment's sensor sits on the same rigid body as the
//!   segment `NAME` (its `mount` says how): the sensors' gyro axes are fused by least squares into
//!   one body rate ([`imu_core::tracker::Tracker::set_rigid_group`]), which is how two 2-axis
//!   modules on one link give a 3-D rate (the thesis's experiments 6–7). Relations chain into
//!   groups (`b` with `a`, `c` with `b` = one group `a, b, c`).
//! - `[[joint]] start_deg = A` (hinge) or `start_deg = [ROLL, PITCH, YAW]` (spherical, Z-Y-X) —
//!   the joint's angles at the start of the recording, in degrees, for a chain that does not
//!   start in its zero pose (a robot arm in its home pose, a knee that starts flexed). Without
//!   it the start pose is the zero pose. Only the angles' origin moves: orientations and poses
//!   are the same ([`imu_core::tracker::Tracker::set_start_angles`]).
//!
//! Unknown keys are errors (a misspelt `snesor` would otherwise be silently ignored). Every error
//! names the file, the line and the key, e.g. `arm.toml:7: key 'joint[0].kind': ...`.

use std::path::{Path, PathBuf};

use imu_core::chain::{
    ChainBuilder, ChainError, ChainSpec, JointDef, JointKind, JointMethod, SegmentDef,
};
use imu_core::tracker::JointAngles;
use serde::Deserialize;
use toml::Spanned;

use crate::error::{Error, Result, io_err};

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct ChainFile {
    #[serde(default)]
    segment: Vec<Spanned<SegmentToml>>,
    #[serde(default)]
    joint: Vec<Spanned<JointToml>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct SegmentToml {
    name: String,
    sensor: String,
    mount: Option<[f32; 4]>,
    length: Option<f32>,
    offset: Option<[f32; 3]>,
    module: Option<u8>,
    rigid_with: Option<Spanned<String>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct JointToml {
    name: String,
    parent: String,
    child: String,
    kind: Spanned<String>,
    axis: Option<[f32; 3]>,
    method: Option<Spanned<String>>,
    /// One angle (hinge) or three (spherical), checked in [`parse_chain`] for clear messages.
    start_deg: Option<Spanned<toml::Value>>,
}

/// A parsed chain file.
#[derive(Debug, Clone, PartialEq)]
pub struct LoadedChain {
    /// The validated chain.
    pub spec: ChainSpec,
    /// Where it came from (`<independent>` when built from sensor names).
    pub path: PathBuf,
    /// The file's text (stored verbatim in MCAP metadata).
    pub text: String,
    /// Per segment: the module address from `module = N`, if given.
    pub modules: Vec<Option<u8>>,
    /// Groups of segments that are one rigid body (from `rigid_with`), each sorted, at least two
    /// segments, disjoint.
    pub rigid_groups: Vec<Vec<usize>>,
    /// Per joint: its angles at the start, from `start_deg` (radians here), if given.
    pub start_angles: Vec<Option<JointAngles>>,
}

impl LoadedChain {
    /// Independent sensors (no chain file): one segment per sensor, no joints.
    pub fn independent(sensors: &[String]) -> Result<Self> {
        let names: Vec<&str> = sensors.iter().map(String::as_str).collect();
        let spec = ChainSpec::independent(&names).map_err(|e| Error::Core {
            origin: "sensors of the recording".into(),
            message: e.to_string(),
        })?;
        Ok(Self {
            spec,
            path: PathBuf::from("<independent>"),
            text: String::new(),
            modules: vec![None; sensors.len()],
            rigid_groups: Vec::new(),
            start_angles: Vec::new(),
        })
    }

    /// Sensor names of the segments, in segment order.
    pub fn sensor_names(&self) -> Vec<String> {
        self.spec
            .segments()
            .iter()
            .map(|s| s.sensor.as_str().to_string())
            .collect()
    }

    /// Maps every segment to the index of its sensor in `available` (the recording's sensors).
    /// A segment whose sensor is missing is an [`Error::MissingSensor`].
    pub fn match_sensors(&self, available: &[String]) -> Result<Vec<usize>> {
        self.spec
            .segments()
            .iter()
            .map(|seg| {
                available
                    .iter()
                    .position(|a| a == seg.sensor.as_str())
                    .ok_or_else(|| Error::MissingSensor {
                        chain: self.path.clone(),
                        segment: seg.name.as_str().to_string(),
                        sensor: seg.sensor.as_str().to_string(),
                        available: available.to_vec(),
                    })
            })
            .collect()
    }

    /// The sensor name of module `id` in a raw recording: the `sensor` of the segment that
    /// claims it with `module = id`, else `m<id>`.
    pub fn module_sensor_name(&self, id: u8) -> String {
        self.modules
            .iter()
            .position(|m| *m == Some(id))
            .and_then(|i| self.spec.segment(i))
            .map_or_else(|| module_name(id), |s| s.sensor.as_str().to_string())
    }
}

/// Default sensor name of network module `id`: `m<id>`.
pub fn module_name(id: u8) -> String {
    format!("m{id}")
}

/// 1-based line of byte `offset` in `text`.
pub fn line_of(text: &str, offset: usize) -> u64 {
    text.as_bytes()[..offset.min(text.len())]
        .iter()
        .filter(|b| **b == b'\n')
        .count() as u64
        + 1
}

/// Reads and validates a chain file.
pub fn load_chain(path: impl AsRef<Path>) -> Result<LoadedChain> {
    let path = path.as_ref();
    let text = std::fs::read_to_string(path).map_err(|e| io_err(path, "read", e))?;
    parse_chain(path, &text)
}

/// Parses chain TOML text; `path` is used in messages.
pub fn parse_chain(path: &Path, text: &str) -> Result<LoadedChain> {
    let toml_err = |line: Option<u64>, key: String, message: String| Error::Toml {
        path: path.to_path_buf(),
        line,
        key,
        message,
    };
    let file: ChainFile = toml::from_str(text).map_err(|e| {
        let line = e.span().map(|s| line_of(text, s.start));
        let message = e.message().trim().to_string();
        let key = key_of(&e, text);
        toml_err(line, key, message)
    })?;
    let mut b = ChainBuilder::new();
    let seg_line = |i: usize| file.segment.get(i).map(|s| line_of(text, s.span().start));
    let joint_line = |i: usize| file.joint.get(i).map(|s| line_of(text, s.span().start));
    let map_chain = |e: ChainError| -> Error {
        let (line, key) = chain_error_location(&e, &file, &seg_line, &joint_line);
        // The key's own line when the table writes it (else the table's).
        let line = key_line(text, &file, &key).or(line);
        toml_err(line, key, e.to_string())
    };
    let mut modules = Vec::new();
    let mut start_angles = Vec::new();
    for (i, seg) in file.segment.iter().enumerate() {
        let s = seg.get_ref();
        if let Some(m) = s.module {
            if m > 31 {
                return Err(toml_err(
                    seg_line(i),
                    format!("segment[{i}].module"),
                    format!("module {m} is not a network address 0..=31"),
                ));
            }
            if let Some(j) = modules.iter().position(|x| *x == Some(m)) {
                return Err(toml_err(
                    seg_line(i),
                    format!("segment[{i}].module"),
                    format!("module {m} is already used by segment[{j}]"),
                ));
            }
        }
        modules.push(s.module);
        let def = SegmentDef {
            name: &s.name,
            sensor: &s.sensor,
            mount: s.mount,
            length_m: s.length,
            offset_m: s.offset,
        };
        b.add_segment(&def).map_err(map_chain)?;
    }
    for (i, j) in file.joint.iter().enumerate() {
        let jt = j.get_ref();
        let kind = match jt.kind.get_ref().as_str() {
            "hinge" => JointKind::Hinge { axis: jt.axis },
            "spherical" => {
                if jt.axis.is_some() {
                    return Err(toml_err(
                        joint_line(i),
                        format!("joint[{i}].axis"),
                        "a spherical joint has no axis".into(),
                    ));
                }
                JointKind::Spherical
            }
            other => {
                return Err(toml_err(
                    Some(line_of(text, jt.kind.span().start)),
                    format!("joint[{i}].kind"),
                    format!("'{other}' is not a joint kind (hinge | spherical)"),
                ));
            }
        };
        let method = match &jt.method {
            Some(m) => Some(JointMethod::parse(m.get_ref()).ok_or_else(|| {
                toml_err(
                    Some(line_of(text, m.span().start)),
                    format!("joint[{i}].method"),
                    format!(
                        "'{}' is not a method (thesis | orientation | constrained | fused | best)",
                        m.get_ref()
                    ),
                )
            })?),
            None => None,
        };
        start_angles.push(match &jt.start_deg {
            None => None,
            Some(start) => {
                let err = |message: String| {
                    toml_err(
                        Some(line_of(text, start.span().start)),
                        format!("joint[{i}].start_deg"),
                        message,
                    )
                };
                let number = |v: &toml::Value| match v {
                    toml::Value::Float(a) => Some(*a),
                    toml::Value::Integer(a) => Some(*a as f64),
                    _ => None,
                };
                let degrees: Option<Vec<f64>> = match start.get_ref() {
                    toml::Value::Array(items) => items.iter().map(number).collect(),
                    one => number(one).map(|a| vec![a]),
                };
                let degrees = degrees.ok_or_else(|| {
                    err("not degrees: a number for a hinge, [roll, pitch, yaw] for a spherical joint".into())
                })?;
                if !degrees.iter().all(|a| a.is_finite()) {
                    return Err(err("the angles must be finite".into()));
                }
                let rad = |k: usize| degrees[k].to_radians() as f32;
                Some(match (kind, degrees.len()) {
                    (JointKind::Hinge { .. }, 1) => JointAngles::Hinge { angle_rad: rad(0) },
                    (JointKind::Spherical, 3) => JointAngles::Spherical {
                        roll_rad: rad(0),
                        pitch_rad: rad(1),
                        yaw_rad: rad(2),
                    },
                    (JointKind::Hinge { .. }, _) => {
                        return Err(err(
                            "a hinge starts at one angle (start_deg = 30.0), not three".into(),
                        ));
                    }
                    (JointKind::Spherical, _) => {
                        return Err(err(
                            "a spherical joint starts at three angles, [roll, pitch, yaw] in degrees"
                                .into(),
                        ));
                    }
                })
            }
        });
        let def = JointDef {
            name: &jt.name,
            parent: &jt.parent,
            child: &jt.child,
            kind,
            method,
        };
        b.add_joint(&def).map_err(map_chain)?;
    }
    let spec = b.build().map_err(map_chain)?;
    // Rigid groups: union of the `rigid_with` relations.
    let n = file.segment.len();
    let mut group_of: Vec<usize> = (0..n).collect();
    fn root(g: &mut [usize], mut i: usize) -> usize {
        while g[i] != i {
            g[i] = g[g[i]];
            i = g[i];
        }
        i
    }
    for (i, seg) in file.segment.iter().enumerate() {
        let Some(other) = &seg.get_ref().rigid_with else {
            continue;
        };
        let at = Some(line_of(text, other.span().start));
        let key = format!("segment[{i}].rigid_with");
        let Some(j) = file
            .segment
            .iter()
            .position(|s| s.get_ref().name == *other.get_ref())
        else {
            return Err(toml_err(
                at,
                key,
                format!("'{}' is not a segment of this chain", other.get_ref()),
            ));
        };
        if j == i {
            return Err(toml_err(
                at,
                key,
                "a segment cannot be rigid with itself".into(),
            ));
        }
        let (a, b) = (root(&mut group_of, i), root(&mut group_of, j));
        group_of[a.max(b)] = a.min(b);
    }
    let roots: Vec<usize> = (0..n).map(|i| root(&mut group_of, i)).collect();
    let rigid_groups: Vec<Vec<usize>> = (0..n)
        .filter(|&r| roots[r] == r)
        .map(|r| (0..n).filter(|&k| roots[k] == r).collect::<Vec<_>>())
        .filter(|g| g.len() > 1)
        .collect();
    Ok(LoadedChain {
        spec,
        path: path.to_path_buf(),
        text: text.to_string(),
        modules,
        rigid_groups,
        start_angles,
    })
}

/// The key a TOML/serde error names: "unknown field `snesor`, expected one of ...", "missing
/// field `sensor`", or for "duplicate key" the key its span covers in `text`. Empty for a syntax
/// error, whose quoted words are the tokens the parser expected ("expected newline, `#`").
pub(crate) fn key_of(e: &toml::de::Error, text: &str) -> String {
    let message = e.message();
    if message.starts_with("duplicate key") {
        return e
            .span()
            .and_then(|s| text.get(s))
            .map(|k| k.trim().trim_matches('"').to_string())
            .unwrap_or_default();
    }
    const NAMING: [&str; 3] = ["unknown field", "missing field", "duplicate field"];
    if !NAMING.iter().any(|p| message.starts_with(p)) {
        return String::new();
    }
    message
        .split('`')
        .nth(1)
        .map(str::to_string)
        .unwrap_or_default()
}

/// The 1-based line of `key` (`segment[i].field` or `joint[i].field`) inside its table in
/// `text`, when the table writes that field (a dotted or inline-table spelling is not found:
/// the caller keeps the table's line).
fn key_line(text: &str, file: &ChainFile, key: &str) -> Option<u64> {
    let (kind, rest) = key.split_once('[')?;
    let (index, field) = rest.split_once("].")?;
    let index: usize = index.parse().ok()?;
    let span = match kind {
        "segment" => file.segment.get(index)?.span(),
        "joint" => file.joint.get(index)?.span(),
        _ => return None,
    };
    // (The span covers the `[[joint]]` header: the table runs from it to the next header.)
    let table = text.get(span.start..)?;
    let mut offset = 0;
    for (k, line) in table.split_inclusive('\n').enumerate() {
        let t = line.trim_start();
        if k > 0 && t.starts_with('[') {
            break;
        }
        if let Some(after) = t.strip_prefix(field)
            && after.trim_start().starts_with('=')
        {
            return Some(line_of(text, span.start + offset));
        }
        offset += line.len();
    }
    None
}

fn chain_error_location(
    e: &ChainError,
    file: &ChainFile,
    seg_line: &dyn Fn(usize) -> Option<u64>,
    joint_line: &dyn Fn(usize) -> Option<u64>,
) -> (Option<u64>, String) {
    use imu_core::chain::ItemKind;
    let item = |kind: &ItemKind, index: usize, field: &str| match kind {
        ItemKind::Segment => (seg_line(index), format!("segment[{index}].{field}")),
        ItemKind::Joint => (joint_line(index), format!("joint[{index}].{field}")),
    };
    let joint_named = |name: &str, field: &str| {
        let i = file.joint.iter().position(|j| j.get_ref().name == name);
        match i {
            Some(i) => (joint_line(i), format!("joint[{i}].{field}")),
            None => (None, String::new()),
        }
    };
    match e {
        ChainError::NoSegments => (None, "segment".into()),
        ChainError::TooManyLinks { item: k, index, .. } => item(k, *index, "name"),
        ChainError::EmptyName {
            item: k,
            index,
            field,
        } => item(k, *index, field),
        ChainError::NameTooLong {
            item: k,
            index,
            field,
            ..
        } => item(k, *index, field),
        ChainError::DuplicateName {
            item: k,
            field,
            second,
            ..
        } => item(k, *second, field),
        ChainError::UnknownSegment {
            joint_index, field, ..
        } => (
            joint_line(*joint_index),
            format!("joint[{joint_index}].{field}"),
        ),
        ChainError::MultipleParents { second_joint, .. } => joint_named(second_joint, "child"),
        ChainError::RootHasParent { joint, .. } => joint_named(joint, "child"),
        ChainError::Cycle { joint, .. } => joint_named(joint, "child"),
        ChainError::ZeroAxis { index, .. } => (joint_line(*index), format!("joint[{index}].axis")),
        ChainError::NonUnitQuaternion { index, .. } => {
            (seg_line(*index), format!("segment[{index}].mount"))
        }
        ChainError::BadNumber {
            item: k,
            index,
            field,
            ..
        } => item(k, *index, field),
        ChainError::MethodUnavailable { joint, .. } => joint_named(joint, "method"),
        _ => (None, String::new()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const GOOD: &str = r#"
[[segment]]
name = "upper_arm"
sensor = "seg2"
module = 2

[[segment]]
name = "forearm"
sensor = "seg3"
mount = [1.0, 0.0, 0.0, 0.0]
length = 0.30

[[joint]]
name = "elbow"
parent = "upper_arm"
child = "forearm"
kind = "hinge"
axis = [1.0, 0.0, 0.0]
"#;

    fn err(text: &str) -> String {
        parse_chain(Path::new("c.toml"), text)
            .unwrap_err()
            .to_string()
    }

    #[test]
    fn parses_formats_example() {
        let c = parse_chain(Path::new("c.toml"), GOOD).unwrap();
        assert_eq!(c.spec.segment_count(), 2);
        assert_eq!(c.spec.joint_count(), 1);
        assert_eq!(c.sensor_names(), vec!["seg2", "seg3"]);
        assert_eq!(c.module_sensor_name(2), "seg2");
        assert_eq!(c.module_sensor_name(5), "m5");
        assert_eq!(
            c.match_sensors(&["seg3".into(), "seg2".into()]).unwrap(),
            vec![1, 0]
        );
        let e = c
            .match_sensors(&["seg2".into(), "x".into()])
            .unwrap_err()
            .to_string();
        assert_eq!(
            e,
            "c.toml: segment 'forearm' uses sensor 'seg3', which the recording lacks (it has: seg2, x)"
        );
    }

    #[test]
    fn start_angles_are_read_in_degrees_and_checked_against_the_joint_kind() {
        let with = |start: &str| {
            GOOD.replace(
                "axis = [1.0, 0.0, 0.0]",
                &format!("axis = [1.0, 0.0, 0.0]\nstart_deg = {start}"),
            )
        };
        let c = parse_chain(Path::new("c.toml"), GOOD).unwrap();
        assert_eq!(c.start_angles, vec![None]);
        for text in ["-90", "-90.0"] {
            let c = parse_chain(Path::new("c.toml"), &with(text)).unwrap();
            assert_eq!(
                c.start_angles,
                vec![Some(JointAngles::Hinge {
                    angle_rad: (-90f64).to_radians() as f32
                })],
                "{text}"
            );
        }
        let spherical = with("[10.0, -20, 30.0]").replace(
            "kind = \"hinge\"\naxis = [1.0, 0.0, 0.0]",
            "kind = \"spherical\"",
        );
        let c = parse_chain(Path::new("c.toml"), &spherical).unwrap();
        assert_eq!(
            c.start_angles,
            vec![Some(JointAngles::Spherical {
                roll_rad: 10f64.to_radians() as f32,
                pitch_rad: (-20f64).to_radians() as f32,
                yaw_rad: 30f64.to_radians() as f32,
            })]
        );
        let e = err(&with("[1.0, 2.0, 3.0]"));
        assert!(
            e.starts_with("c.toml:19: key 'joint[0].start_deg'") && e.contains("one angle"),
            "{e}"
        );
        let e = err(&spherical.replace("[10.0, -20, 30.0]", "45.0"));
        assert!(
            e.contains("key 'joint[0].start_deg'") && e.contains("three angles"),
            "{e}"
        );
        let e = err(&with("nan"));
        assert!(
            e.contains("key 'joint[0].start_deg'") && e.contains("finite"),
            "{e}"
        );
        let e = err(&with("\"-90\""));
        assert!(
            e.contains("c.toml:19") && e.contains("start_deg") && e.contains("not degrees"),
            "{e}"
        );
    }

    #[test]
    fn errors_name_line_and_key() {
        let e = err(&GOOD.replace("sensor = \"seg3\"", "snesor = \"seg3\""));
        assert!(e.starts_with("c.toml:9: key 'snesor'"), "{e}");
        let e = err(&GOOD.replace("kind = \"hinge\"", "kind = \"hnige\""));
        assert!(e.starts_with("c.toml:17: key 'joint[0].kind'"), "{e}");
        let e = err(&GOOD.replace("child = \"forearm\"", "child = \"hand\""));
        assert!(
            e.starts_with("c.toml:16: key 'joint[0].child'") && e.contains("hand"),
            "{e}"
        );
        let e = err(&GOOD.replace("axis = [1.0, 0.0, 0.0]", "axis = [0.0, 0.0, 0.0]"));
        assert!(
            e.starts_with("c.toml:18: key 'joint[0].axis'") && e.contains("zero"),
            "{e}"
        );
        let e = err(&GOOD.replace(
            "mount = [1.0, 0.0, 0.0, 0.0]",
            "mount = [2.0, 0.0, 0.0, 0.0]",
        ));
        assert!(e.starts_with("c.toml:10: key 'segment[1].mount'"), "{e}");
        let e = err(&GOOD.replace("length = 0.30", "length = \"long\""));
        assert!(e.starts_with("c.toml:11"), "{e}");
        // A syntax error names its line; the tokens the parser expected are no key.
        let e = err(&GOOD.replace("[[joint]]", "[1joint]]"));
        assert!(e.starts_with("c.toml:13: ") && !e.contains("key '"), "{e}");
        let e = err(&GOOD.replace("name = \"elbow\"", "name = \"elbow\"\nname = \"knee\""));
        assert!(e.contains("key 'name'") && e.contains("duplicate"), "{e}");
        let e = err("");
        assert!(e.contains("no segments"), "{e}");
        let e = err(&GOOD.replace("module = 2", "module = 40"));
        assert!(e.contains("segment[0].module"), "{e}");
    }

    #[test]
    fn rigid_with_makes_groups_and_names_its_errors() {
        let text = r#"
[[segment]]
name = "a"
sensor = "s0"

[[segment]]
name = "b"
sensor = "s1"
rigid_with = "a"

[[segment]]
name = "c"
sensor = "s2"

[[segment]]
name = "d"
sensor = "s3"
rigid_with = "b"
"#;
        let c = parse_chain(Path::new("c.toml"), text).unwrap();
        assert_eq!(c.rigid_groups, vec![vec![0, 1, 3]]);
        assert!(
            parse_chain(Path::new("c.toml"), GOOD)
                .unwrap()
                .rigid_groups
                .is_empty()
        );
        let e = err(&text.replace("rigid_with = \"b\"", "rigid_with = \"x\""));
        assert!(
            e.starts_with("c.toml:18: key 'segment[3].rigid_with'")
                && e.contains("'x' is not a segment"),
            "{e}"
        );
        let e = err(&text.replace("rigid_with = \"a\"", "rigid_with = \"b\""));
        assert!(
            e.contains("segment[1].rigid_with") && e.contains("itself"),
            "{e}"
        );
    }
}
