//! The real binary in a real (virtual) X window: Xvfb + glow, the simulator connected from the
//! command line, and the app's own screenshot of itself after a few seconds.
//! Needs `Xvfb` and Mesa (Debian: xvfb libgl1-mesa-dri libegl1); skipped when Xvfb is missing
//! unless IMU_REQUIRE_EXTERNAL=1.

use std::process::{Command, Stdio};
use std::time::Duration;

fn require_external() -> bool {
    std::env::var("IMU_REQUIRE_EXTERNAL").is_ok_and(|v| v == "1")
}

struct Xvfb(std::process::Child);

impl Drop for Xvfb {
    fn drop(&mut self) {
        // SIGTERM lets Xvfb remove its lock file and socket; SIGKILL only if that fails.
        let terminated = Command::new("kill")
            .args(["-TERM", &self.0.id().to_string()])
            .status()
            .is_ok_and(|s| s.success());
        if !terminated {
            let _ = self.0.kill();
        }
        let _ = self.0.wait();
    }
}

/// A fresh Xvfb and its display name; `None` (after saying so) when Xvfb is missing.
fn start_xvfb() -> Option<(Xvfb, String)> {
    if Command::new("Xvfb")
        .arg("-help")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .is_err()
    {
        assert!(
            !require_external(),
            "Xvfb is required (IMU_REQUIRE_EXTERNAL=1) but missing"
        );
        println!("skipping: Xvfb not found (Debian: apt-get install xvfb libgl1-mesa-dri)");
        return None;
    }
    // Xvfb picks a free display itself and writes its number to stdout once it is ready.
    let mut child = Command::new("Xvfb")
        .args([
            "-displayfd",
            "1",
            "-screen",
            "0",
            "1600x900x24",
            "-nolisten",
            "tcp",
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("start Xvfb");
    let stdout = child.stdout.take().expect("Xvfb stdout");
    let xvfb = Xvfb(child);
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let mut line = String::new();
        let _ = std::io::BufRead::read_line(&mut std::io::BufReader::new(stdout), &mut line);
        let _ = tx.send(line);
    });
    let line = rx
        .recv_timeout(Duration::from_secs(20))
        .expect("Xvfb reported no display within 20 s");
    let number: u32 = line
        .trim()
        .parse()
        .unwrap_or_else(|_| panic!("Xvfb wrote `{line}` instead of a display number"));
    Some((xvfb, format!(":{number}")))
}

/// `imu-gui ARGS` on `display`, with software GL.
fn imu_gui(display: &str) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_imu-gui"));
    c.env("DISPLAY", display)
        .env("LIBGL_ALWAYS_SOFTWARE", "1")
        .env_remove("WAYLAND_DISPLAY");
    c
}

#[test]
fn a_smoke_run_whose_source_does_not_open_fails() {
    let Some((xvfb, display)) = start_xvfb() else {
        return;
    };
    let missing = std::env::temp_dir().join(format!("imu-gui-missing-{}.mcap", std::process::id()));
    let out = imu_gui(&display)
        .arg("--replay")
        .arg(&missing)
        .args(["--quit", "--after-s", "1"])
        .output()
        .expect("run imu-gui");
    drop(xvfb);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success(),
        "exit status {:?}: {stderr}",
        out.status
    );
    assert!(
        stderr.contains("Cannot open the recording")
            && stderr.contains(&*missing.to_string_lossy()),
        "{stderr}"
    );
}

#[test]
fn real_window_under_xvfb_draws_plots_and_takes_a_screenshot() {
    let Some((xvfb, display)) = start_xvfb() else {
        return;
    };
    let dir = std::env::temp_dir().join(format!("imu-gui-xvfb-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let shot = dir.join("shot.png");
    let rec = dir.join("smoke.mcap");
    let out = imu_gui(&display)
        .args([
            "--sim",
            "fanuc-exp2",
            "--module",
            "2",
            "--after-s",
            "5",
            "--size",
            "1600",
            "900",
        ])
        .arg("--screenshot")
        .arg(&shot)
        .arg("--record")
        .arg(&rec)
        .output()
        .expect("run imu-gui");
    drop(xvfb);
    let stderr = String::from_utf8_lossy(&out.stderr);
    let stdout = String::from_utf8_lossy(&out.stdout);
    println!("{stdout}");
    assert!(
        stdout.contains("frame stats"),
        "no frame stats printed: {stdout}\n{stderr}"
    );
    assert!(
        out.status.success(),
        "imu-gui failed: {:?}\n{stderr}",
        out.status
    );

    // The screenshot is a real picture of the window, not a blank frame.
    let decoder = png::Decoder::new(std::io::BufReader::new(
        std::fs::File::open(&shot).expect("screenshot written"),
    ));
    let mut reader = decoder.read_info().expect("PNG header");
    let mut buf = vec![0; reader.output_buffer_size().expect("PNG size")];
    let info = reader.next_frame(&mut buf).expect("PNG data");
    assert!(
        info.width >= 800 && info.height >= 500,
        "{}x{}",
        info.width,
        info.height
    );
    let px = &buf[..info.buffer_size()];
    let mut colours = std::collections::HashSet::new();
    for p in px.chunks_exact(4).step_by(97) {
        colours.insert([p[0] >> 3, p[1] >> 3, p[2] >> 3]);
    }
    assert!(
        colours.len() > 20,
        "only {} distinct colours: the window looks empty",
        colours.len()
    );
    println!(
        "screenshot {}x{}, {} colour classes",
        info.width,
        info.height,
        colours.len()
    );

    // Closing the window finished the recording it started from the command line.
    let bytes = std::fs::read(&rec).expect("recording written");
    assert!(
        mcap::Summary::read(&bytes).expect("valid MCAP").is_some(),
        "MCAP has a summary"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
