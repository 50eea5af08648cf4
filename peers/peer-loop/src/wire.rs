//! The frames on a peer runtime's wire: the project's own `#[repr(C)]` frames, sent as
//! their bytes (a runtime moves bytes; the frames are plain numbers without padding,
//! as their compile-time layout checks in `frames` hold).

use frames::{Frame, LAYOUT_VERSION, MAGIC};

/// `frame`'s bytes.
pub fn bytes<F: Frame>(frame: &F) -> &[u8] {
    // SAFETY: F is #[repr(C)] of integers and floats with no padding (frames' layout
    // checks), so every byte is initialised; the slice borrows `frame`.
    unsafe { std::slice::from_raw_parts((frame as *const F).cast::<u8>(), size_of::<F>()) }
}

/// The frame in `bytes`, if they are one of kind `F` (its size, magic, layout version
/// and kind); why not otherwise.
pub fn frame<F: Frame>(bytes: &[u8]) -> Result<F, String> {
    if bytes.len() != size_of::<F>() {
        return Err(format!(
            "{} bytes where a {:?} frame has {}",
            bytes.len(),
            F::KIND,
            size_of::<F>()
        ));
    }
    // SAFETY: the length is F's; every bit pattern is a valid F (integers and floats
    // only); read_unaligned takes no alignment from the runtime's buffer.
    let f: F = unsafe { std::ptr::read_unaligned(bytes.as_ptr().cast::<F>()) };
    let h = f.header();
    if h.magic != MAGIC || h.layout_version != LAYOUT_VERSION || h.kind != F::KIND as u16 {
        return Err(format!(
            "not a {:?} frame of this layout (magic {:#x}, version {}, kind {})",
            F::KIND,
            h.magic,
            h.layout_version,
            h.kind
        ));
    }
    Ok(f)
}

#[cfg(test)]
mod tests {
    use super::*;
    use frames::{CommandFrame, EstimateFrame, FrameHeader, FrameKind, MeasurementFrame};

    #[test]
    fn a_frame_read_back_from_its_bytes_is_itself_and_others_are_refused() {
        let mut m = MeasurementFrame::new(7, 7_000_000, [1.0, -2.0, 3.5], 6, 0);
        m.applied_snap_command = [0.25, 0.5, -1.0];
        m.header.publish_time_ns = 123_456_789;
        let back: MeasurementFrame = frame(bytes(&m)).expect("a measurement");
        assert_eq!(back, m);
        assert!(frame::<EstimateFrame>(bytes(&m)).is_err());
        assert!(frame::<MeasurementFrame>(&bytes(&m)[1..]).is_err());
        let c = CommandFrame::thrust_only(FrameHeader::new(FrameKind::Command, 3, 0, 0), 9.8, 3);
        let mut wrong = bytes(&c).to_vec();
        wrong[0] ^= 0xff;
        assert!(frame::<CommandFrame>(&wrong).unwrap_err().contains("not a"));
    }
}
