//! Any bytes as a compact frame's image (format 3, `precut_host::golden::compact`): the fixed
//! part, the validity bits and the pixels decode or give a named error, and a decoded image
//! rebuilds into a core frame, never a panic, whatever the sizes, intrinsics, pose or depths.
#![no_main]

use libfuzzer_sys::fuzz_target;
use precut_core::cloud::Frame;
use precut_core::Vec3;
use precut_host::golden::compact::{valid_pixels, Fixed, FIXED_LEN};

fuzz_target!(|data: &[u8]| {
    let Some((fixed, rest)) = data.split_first_chunk::<FIXED_LEN>() else {
        return;
    };
    let Ok(f) = Fixed::parse(fixed) else {
        return;
    };
    let Some((mask, rest)) = rest.split_at_checked(f.mask_len().min(rest.len())) else {
        return;
    };
    let n = valid_pixels(mask, f.width * f.height);
    match f.decode(mask, rest) {
        Ok(d) => {
            assert_eq!(d.depth.len(), f.width * f.height);
            assert!(n <= d.depth.len());
            let mut frame = Box::new(Frame::new());
            let t = d.translation;
            let _ = d.rebuild(0.0, Vec3::new(t[0], t[1], t[2]), Vec3::zeros(), 0.7, &mut frame);
        }
        Err(e) => assert!(!e.is_empty()),
    }
});
