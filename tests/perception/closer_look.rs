//! A closer look where the pose model lost someone falling: the real model
//! on ONNX Runtime, frames made of a real photograph of a person.

use image::{Rgb, RgbImage, imageops};
use nuni::onnx::Runtime;
use nuni::perception::budget::{BudgetSettings, Poses, Posing};
use nuni::perception::pose::{Person, inside};
use nuni::perception::yolo::YoloPose;

const W: u32 = 640;
const H: u32 = 360;

/// The left-hand player of the basketball fixture, alone.
fn player() -> RgbImage {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/pose/basketball1.png");
    let img = image::open(path).unwrap().to_rgb8();
    imageops::crop_imm(&img, 34, 80, 136, 400).to_image()
}

/// A dim room with `p` scaled to `h` pixels tall, its top left at (x, y),
/// at `light` of its brightness; and where it lies in the frame.
fn frame(p: &RgbImage, (x, y): (u32, u32), h: u32, light: f32) -> (RgbImage, [f32; 4]) {
    let w = (p.width() * h / p.height()).max(1);
    let p = imageops::resize(p, w, h, imageops::FilterType::Triangle);
    let mut f = RgbImage::from_pixel(W, H, Rgb([22, 22, 26]));
    for (px, py, c) in p.enumerate_pixels() {
        if x + px < W && y + py < H {
            f.put_pixel(
                x + px,
                y + py,
                Rgb(c.0.map(|v| (f32::from(v) * light) as u8)),
            );
        }
    }
    let at = [x as f32, y as f32, (x + w) as f32, (y + h) as f32];
    (f, at)
}

/// Standing for 2 s, half a second going down (the box's top dropping,
/// the body darker as it leaves the lamp's light), then lying far off in
/// the dark: what the model sees (its own pass) and what the pose path
/// hands on, frame by frame, at 15 fps.
fn fall(model: &mut YoloPose, fell: bool) -> Vec<(Vec<Person>, Vec<Person>, [f32; 4])> {
    let standing = player();
    let lying = imageops::rotate90(&standing);
    let mut posing = Posing::new(BudgetSettings::off());
    (0..75u32)
        .map(|i| {
            let t = f64::from(i) / 15.0;
            let (f, at) = if t < 2.0 && fell {
                frame(&standing, (300, 60), 200, 1.0)
            } else if t < 2.5 && fell {
                let k = (t - 2.0) / 0.5;
                let h = 200 - (k * 120.0) as u32;
                frame(
                    &standing,
                    (300, 60 + (k * 150.0) as u32),
                    h,
                    1.0 - k as f32 * 0.5,
                )
            } else {
                frame(&lying, (250, 262), 40, 0.5)
            };
            let size = (W as usize, H as usize);
            let own = model.detect(f.as_raw(), size.0, size.1).unwrap();
            let handed = match posing.poses(model, f.as_raw(), size, t, false).unwrap() {
                Poses::Inferred(p) => p,
                Poses::Reused(_) => panic!("the budget is off: every frame is the model's"),
            };
            (own, handed, at)
        })
        .collect()
}

#[test]
fn a_person_lost_falling_far_off_in_the_dark_is_found_by_a_closer_look() {
    let rt = Runtime::cpu(2).unwrap();
    let mut model = YoloPose::load(&rt, &super::pose_reference::model_path(), 0.25, 0.7).unwrap();
    let frames = fall(&mut model, true);
    // Seen standing and going down by the model itself.
    assert!(
        frames[..37]
            .iter()
            .all(|(own, handed, _)| own.len() == 1 && handed == own)
    );
    // Lying far off and dim, the model's own pass finds nobody...
    let lying = &frames[38..];
    assert!(lying.iter().all(|(own, _, _)| own.is_empty()));
    // ...and the closer look where they went down finds them, every frame
    // (looked at again as long as they are found), where they are.
    for (_, handed, at) in lying {
        assert_eq!(handed.len(), 1, "{handed:?}");
        let b = handed[0].bbox;
        assert!(inside(&b, at) > 0.9, "{b:?} is not where they lie, {at:?}");
        assert!(handed[0].width() > handed[0].height(), "found lying");
    }

    // The same picture with no fall before it: nobody was lost there, so
    // nobody is looked for.
    let frames = fall(&mut model, false);
    assert!(
        frames
            .iter()
            .all(|(own, handed, _)| own.is_empty() && handed.is_empty())
    );
}
