//! `nuni annotate` on a real picture of a person: the real pose model, the
//! real encoder, and the output decoded again to see what was drawn.

use crate::common::*;
use std::path::Path;
use std::process::Command;
use std::time::Duration;

/// Every frame of a video, decoded by nuni's own source: (width, height,
/// RGB) each.
fn decode(video: &Path) -> Vec<(u32, u32, Vec<u8>)> {
    let mut s = nuni::source::Settings::for_url(&video.display().to_string());
    s.pace = false;
    s.lossless = true;
    let src = nuni::source::Source::spawn(s).unwrap();
    let slot = src.frames();
    let mut frames = Vec::new();
    while let Ok(f) = slot.recv_blocking(Duration::from_secs(30)) {
        frames.push((f.width, f.height, f.rgb.clone()));
    }
    drop(slot);
    src.join().unwrap();
    frames
}

fn px(f: &(u32, u32, Vec<u8>), x: f32, y: f32) -> [u8; 3] {
    let i = (y.round() as usize * f.0 as usize + x.round() as usize) * 3;
    [f.2[i], f.2[i + 1], f.2[i + 2]]
}

/// The main person's colour, allowing for 4:2:0 and compression.
fn amber(p: [u8; 3]) -> bool {
    p[0] > 190 && (130..=235).contains(&p[1]) && p[2] < 110
}

/// `nuni annotate VIDEO --out OUT`, the pose model run on the video itself.
fn annotate(video: &Path, out: &Path) -> Command {
    let mut cmd = nuni();
    cmd.arg("annotate")
        .arg(video)
        .arg("--out")
        .arg(out)
        .arg("--no-cache");
    cmd
}

#[test]
fn annotate_draws_the_main_persons_skeleton_and_box_into_an_h264_file() {
    let dir = tempfile::tempdir().unwrap();
    let video = person_video(dir.path(), 2);
    let out = dir.path().join("annotated.mp4");
    let before_run: usize = std::fs::read_dir(dir.path()).unwrap().count();
    let run = succeeds(&mut annotate(&video, &out));
    let stderr = String::from_utf8_lossy(&run.stderr);
    // --no-cache: the pose model ran on the video itself.
    assert!(
        stderr.contains("30 frames (512x512, poses extracted)"),
        "{stderr}"
    );
    // The output, and no temporary file beside it.
    assert_eq!(
        std::fs::read_dir(dir.path()).unwrap().count(),
        before_run + 1
    );

    let probe = Command::new("ffprobe")
        .args(["-v", "error", "-select_streams", "v:0", "-show_entries"])
        .args(["stream=codec_name", "-of", "csv=p=0"])
        .arg(&out)
        .output()
        .unwrap();
    assert_eq!(String::from_utf8_lossy(&probe.stdout).trim(), "h264");

    let (before, after) = (decode(&video), decode(&out));
    assert_eq!(after.len(), 30);
    assert!(after.iter().all(|f| (f.0, f.1) == (512, 512)));

    // Where the pose reference puts the astronaut's bones, the output is
    // amber and the input was not.
    let expected: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(
            Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/pose/expected.json"),
        )
        .unwrap(),
    )
    .unwrap();
    let person = &expected["images"][0]["persons"][0];
    assert_eq!(expected["images"][0]["file"], "astronaut.png");
    let k: Vec<[f32; 3]> = serde_json::from_value(person["keypoints"].clone()).unwrap();
    let (b, a) = (&before[15], &after[15]);
    let mut checked = 0;
    for (i, j) in nuni::annotate::draw::BONES {
        if k[i][2] < 0.6 || k[j][2] < 0.6 {
            continue;
        }
        let (x, y) = ((k[i][0] + k[j][0]) / 2.0, (k[i][1] + k[j][1]) / 2.0);
        assert!(
            amber(px(a, x, y)),
            "bone {i}-{j} at ({x}, {y}): {:?}",
            px(a, x, y)
        );
        assert!(!amber(px(b, x, y)), "bone {i}-{j} was amber before");
        checked += 1;
    }
    assert!(checked >= 6, "only {checked} confident bones");
    let bbox: [f32; 4] = serde_json::from_value(person["bbox"].clone()).unwrap();
    let left_mid = (bbox[0], (bbox[1] + bbox[3]) / 2.0);
    assert!(
        amber(px(a, left_mid.0, left_mid.1)),
        "box left edge: {:?}",
        px(a, left_mid.0, left_mid.1)
    );
    assert!(!amber(px(b, left_mid.0, left_mid.1)));

    // Away from the person and the captions the picture is as it was.
    let diff: u32 = (440..500)
        .flat_map(|y| (420..500).map(move |x| (x as f32, y as f32)))
        .map(|(x, y)| {
            let (p, q) = (px(b, x, y), px(a, x, y));
            (0..3).map(|c| p[c].abs_diff(q[c]) as u32).sum::<u32>()
        })
        .sum();
    assert!(
        diff / (60 * 80 * 3) < 6,
        "mean difference {}",
        diff / (60 * 80 * 3)
    );

    // The captions: a band at the top left that the photo does not have.
    let dark = (6..20)
        .filter(|&y| px(a, 10.0, y as f32).iter().all(|&c| c < 40))
        .count();
    assert!(dark >= 5, "no caption band");
}

#[test]
fn a_file_that_is_not_a_video_is_refused_with_its_name() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("notes.mp4");
    std::fs::write(&bad, "not a video").unwrap();
    let out = dir.path().join("out.mp4");
    fails_with(&mut annotate(&bad, &out), 1, "notes.mp4");
    let left: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(
        left,
        vec![std::ffi::OsString::from("notes.mp4")],
        "no output, whole or partial"
    );
}
