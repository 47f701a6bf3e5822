//! RGB frames to an H.264 file through FFmpeg (libx264, as Debian's FFmpeg
//! ships it), in whatever container the output name says (`.mp4`, `.mkv`).

use ffmpeg_next as ff;
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum EncodeError {
    #[error("{path}: {what}: {source}", path = .path.display())]
    Ffmpeg {
        path: PathBuf,
        what: &'static str,
        #[source]
        source: ff::Error,
    },
    #[error(
        "this FFmpeg has no H.264 encoder (libx264): install Debian's ffmpeg libraries (scripts/setup)"
    )]
    NoH264,
    #[error("frame of {got} bytes, expected {want} ({width}x{height} RGB)")]
    FrameSize {
        got: usize,
        want: usize,
        width: u32,
        height: u32,
    },
}

fn failed(path: &Path, what: &'static str) -> impl FnOnce(ff::Error) -> EncodeError {
    let path = path.to_owned();
    move |source| EncodeError::Ffmpeg { path, what, source }
}

/// Milliseconds: frames carry their own clip times, whatever the rate.
const TIME_BASE: ff::Rational = ff::Rational(1, 1000);

pub struct H264Writer {
    path: PathBuf,
    out: ff::format::context::Output,
    encoder: ff::encoder::Video,
    scaler: ff::software::scaling::Context,
    rgb: ff::frame::Video,
    yuv: ff::frame::Video,
    stream_tb: ff::Rational,
    last_pts: Option<i64>,
    first_t: Option<f64>,
    /// One frame's length in milliseconds at the nominal rate: without a
    /// duration the muxer's edit list ends at the last frame's start and
    /// players drop it.
    frame_ms: i64,
    width: u32,
    height: u32,
}

/// Without its keys, passwords or handles: debug output may reach a log.
impl std::fmt::Debug for H264Writer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("H264Writer")
            .field("path", &self.path)
            .field("width", &self.width)
            .field("height", &self.height)
            .finish_non_exhaustive()
    }
}

impl H264Writer {
    /// An encoder for `width` x `height` RGB frames at about `fps` (a hint
    /// for rate control; each frame's own time is kept). Odd sizes are
    /// scaled to the even size below: 4:2:0 needs even ones.
    pub fn create(
        path: &Path,
        width: u32,
        height: u32,
        fps: u32,
    ) -> Result<H264Writer, EncodeError> {
        let _ = ff::init();
        let fail = |what| failed(path, what);
        let mut out = ff::format::output(path).map_err(fail("cannot create the output"))?;
        let codec = ff::encoder::find_by_name("libx264")
            .or_else(|| ff::encoder::find(ff::codec::Id::H264))
            .ok_or(EncodeError::NoH264)?;
        let global_header = out
            .format()
            .flags()
            .contains(ff::format::Flags::GLOBAL_HEADER);
        let (w, h) = ((width & !1).max(2), (height & !1).max(2));
        let mut enc = ff::codec::context::Context::new_with_codec(codec)
            .encoder()
            .video()
            .map_err(fail("cannot make an H.264 encoder"))?;
        enc.set_width(w);
        enc.set_height(h);
        enc.set_format(ff::format::Pixel::YUV420P);
        enc.set_time_base(TIME_BASE);
        enc.set_frame_rate(Some(ff::Rational(fps.max(1) as i32, 1)));
        if global_header {
            enc.set_flags(ff::codec::Flags::GLOBAL_HEADER);
        }
        let mut opts = ff::Dictionary::new();
        // An installer looks at this once: fast to make, small enough to mail.
        opts.set("preset", "veryfast");
        opts.set("crf", "23");
        let encoder = enc
            .open_with(opts)
            .map_err(fail("cannot open the H.264 encoder"))?;
        let mut stream = out
            .add_stream(codec)
            .map_err(fail("cannot add a video stream"))?;
        stream.set_parameters(&encoder);
        stream.set_time_base(TIME_BASE);
        out.write_header()
            .map_err(fail("cannot write the header"))?;
        let stream_tb = out.stream(0).map_or(TIME_BASE, |s| s.time_base());
        let scaler = ff::software::scaling::Context::get(
            ff::format::Pixel::RGB24,
            width,
            height,
            ff::format::Pixel::YUV420P,
            w,
            h,
            ff::software::scaling::Flags::BILINEAR,
        )
        .map_err(fail("cannot convert RGB to YUV"))?;
        Ok(H264Writer {
            path: path.to_owned(),
            out,
            encoder,
            scaler,
            rgb: ff::frame::Video::new(ff::format::Pixel::RGB24, width, height),
            yuv: ff::frame::Video::empty(),
            stream_tb,
            last_pts: None,
            first_t: None,
            frame_ms: (1000 / fps.max(1)).max(1) as i64,
            width,
            height,
        })
    }

    /// One frame, tightly packed RGB, shown at clip time `t` seconds.
    pub fn write(&mut self, rgb: &[u8], t: f64) -> Result<(), EncodeError> {
        let row = self.width as usize * 3;
        let want = row * self.height as usize;
        if rgb.len() != want {
            return Err(EncodeError::FrameSize {
                got: rgb.len(),
                want,
                width: self.width,
                height: self.height,
            });
        }
        let stride = self.rgb.stride(0);
        let data = self.rgb.data_mut(0);
        for (y, src) in rgb.chunks_exact(row).enumerate() {
            data[y * stride..y * stride + row].copy_from_slice(src);
        }
        self.scaler
            .run(&self.rgb, &mut self.yuv)
            .map_err(failed(&self.path, "cannot convert a frame"))?;
        // From the first frame's time (a stream may not start at 0), and
        // increasing: two frames in the same millisecond are spaced by one.
        let t0 = *self.first_t.get_or_insert(t);
        let ms = ((t - t0) * 1000.0)
            .round()
            .clamp(0.0, i64::MAX as f64 / 2.0) as i64;
        let pts = ms.max(self.last_pts.map_or(0, |p| p.saturating_add(1)));
        self.last_pts = Some(pts);
        self.yuv.set_pts(Some(pts));
        self.encoder
            .send_frame(&self.yuv)
            .map_err(failed(&self.path, "cannot encode a frame"))?;
        self.drain()
    }

    fn drain(&mut self) -> Result<(), EncodeError> {
        let mut packet = ff::Packet::empty();
        loop {
            match self.encoder.receive_packet(&mut packet) {
                Ok(()) => {}
                // Wants more frames, or has given all it had.
                Err(ff::Error::Eof) => break,
                Err(ff::Error::Other { errno }) if errno == ff::util::error::EAGAIN => break,
                Err(e) => return Err(failed(&self.path, "cannot encode a frame")(e)),
            }
            packet.set_stream(0);
            packet.set_duration(self.frame_ms);
            packet.rescale_ts(TIME_BASE, self.stream_tb);
            packet
                .write_interleaved(&mut self.out)
                .map_err(failed(&self.path, "cannot write a frame"))?;
        }
        Ok(())
    }

    /// Flushes the encoder and closes the file.
    pub fn finish(mut self) -> Result<(), EncodeError> {
        self.encoder
            .send_eof()
            .map_err(failed(&self.path, "cannot finish encoding"))?;
        self.drain()?;
        self.out
            .write_trailer()
            .map_err(failed(&self.path, "cannot finish the file"))
    }
}
