//! The simulator-made fixtures are what their documented command produces (fixtures/README.md).

mod common;

use std::path::Path;

use common::{ok, root, tmp};

/// The fixtures and the arguments that regenerate them (after `simulate`).
const FIXTURES: &[(&str, &[&str])] = &[
    (
        "sim-fanuc-exp1.bin",
        &["--scenario", "fanuc-exp1", "--seed", "1"],
    ),
    (
        "sim-fanuc-exp4.log",
        &["--scenario", "fanuc-exp4", "--seed", "1", "--seconds", "8"],
    ),
    (
        "sim-fanuc-exp2.mcap",
        &[
            "--scenario",
            "fanuc-exp2",
            "--seed",
            "1",
            "--seconds",
            "1.5",
        ],
    ),
    (
        "sim-imu9-random.csv",
        &["--scenario", "imu9-random", "--seed", "1", "--seconds", "6"],
    ),
    (
        "sim-human-arm.csv",
        &["--scenario", "human-arm", "--seed", "1", "--seconds", "2"],
    ),
];

fn mcap_messages(path: &Path) -> Vec<(String, u64, Vec<u8>)> {
    let mut r = imu_io::mcap_io::McapReader::open(path).unwrap();
    let mut items = Vec::new();
    while let Some(item) = r.next_item().unwrap() {
        if let imu_io::mcap_io::McapItem::Message {
            channel,
            log_time_ns,
            data,
        } = item
        {
            let topic = r
                .channel(channel)
                .map(|c| c.topic.clone())
                .unwrap_or_default();
            items.push((topic, log_time_ns, data));
        }
    }
    items
}

#[test]
fn fixtures_match_their_regenerating_command() {
    let dir = tmp("sim-fixtures");
    for (name, args) in FIXTURES {
        let committed = root().join("fixtures").join(name);
        let fresh = dir.join(name);
        let chain = dir.join(format!("{name}.chain.toml"));
        let mut cmd = vec!["simulate"];
        cmd.extend_from_slice(args);
        cmd.extend([
            "--out",
            fresh.to_str().unwrap(),
            "--chain-out",
            chain.to_str().unwrap(),
        ]);
        ok(&cmd);
        let hint = format!(
            "fixtures/{name} is stale: regenerate it with the command in fixtures/README.md"
        );
        assert!(
            std::fs::metadata(&committed).unwrap().len() < 200_000,
            "{name} is over 200 KB"
        );
        if name.ends_with(".mcap") {
            assert_eq!(mcap_messages(&committed), mcap_messages(&fresh), "{hint}");
        } else {
            assert!(
                std::fs::read(&committed).unwrap() == std::fs::read(&fresh).unwrap(),
                "{hint}"
            );
        }
        let stem = name.split_once('.').unwrap().0;
        let committed_chain = root().join("fixtures").join(format!("{stem}.chain.toml"));
        assert_eq!(
            std::fs::read_to_string(committed_chain).unwrap(),
            std::fs::read_to_string(&chain).unwrap(),
            "{hint}"
        );
    }
    std::fs::remove_dir_all(&dir).ok();
}
