//! What the interface's tests share: calling as C calls, and the handles they start from.
#![allow(dead_code)] // each test binary uses its part

use std::ffi::{CStr, CString};
use std::ptr::{null, null_mut};

use hexa_capi::*;

/// The calling thread's last error message.
pub fn last_error() -> String {
    unsafe { CStr::from_ptr(hexa_last_error()) }
        .to_string_lossy()
        .into_owned()
}

/// `status` is `HEXA_OK`, else the message.
pub fn ok(status: HexaStatus) {
    assert_eq!(status, HexaStatus::HexaOk, "{}", last_error());
}

/// Problem text, checked.
pub fn parse(text: &str) -> *mut HexaProblem {
    let (t, n) = (CString::new(text).unwrap(), CString::new("test").unwrap());
    let mut p = null_mut();
    ok(unsafe { hexa_problem_parse(t.as_ptr(), n.as_ptr(), &mut p) });
    p
}

/// The interface's default MPC settings.
pub fn default_settings() -> HexaMpcSettings {
    let mut s = std::mem::MaybeUninit::<HexaMpcSettings>::uninit();
    ok(unsafe { hexa_mpc_settings_default(s.as_mut_ptr()) });
    unsafe { s.assume_init() }
}

/// A reference that holds `point` at heading `yaw` (`point` must outlive it).
pub fn hold(point: &[f64; 3], yaw: f64) -> HexaWaypoints {
    HexaWaypoints {
        times: null(),
        positions: point.as_ptr(),
        count: 1,
        yaw,
    }
}
