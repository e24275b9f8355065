//! What every exported function shares: the status it returns, the last error's message,
//! the guard that keeps a panic from crossing into C, and the checked reading of the
//! caller's pointers.

use std::cell::RefCell;
use std::ffi::{c_char, CStr, CString};
use std::fmt::Display;
use std::panic::{catch_unwind, AssertUnwindSafe};

/// How a call ended. Every function but the `_free`s and `hexa_last_error` returns one;
/// on anything but `HEXA_OK` the outputs are untouched and `hexa_last_error()` says what
/// was wrong.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HexaStatus {
    /// Done.
    HexaOk = 0,
    /// A pointer that must not be null was null.
    HexaNullArgument = 1,
    /// An argument out of range: a NaN, a rotor number past the count, a wrong length.
    HexaInvalidArgument = 2,
    /// A problem file or text that does not check (the message names the file, key and line).
    HexaProblemError = 3,
    /// A controller or estimator that cannot be built or stopped (a state outside the
    /// model's domain, `feedback` without `prepare`); solver failures are not errors, they
    /// fly a fallback counted in the step's statistics.
    HexaControlError = 4,
    /// The plant's or the model's state left the model's domain.
    HexaModelError = 5,
    /// A bug in hexa-mpc: a panic, caught at the boundary. The handle it happened on
    /// should be freed, not used again.
    HexaPanic = 6,
}

/// An error on its way to C: its status and message.
pub(crate) struct Failure {
    status: HexaStatus,
    message: String,
}

impl Failure {
    pub(crate) fn new(status: HexaStatus, message: impl Display) -> Self {
        Self {
            status,
            message: message.to_string(),
        }
    }

    pub(crate) fn invalid(message: impl Display) -> Self {
        Self::new(HexaStatus::HexaInvalidArgument, message)
    }

    pub(crate) fn control(message: impl Display) -> Self {
        Self::new(HexaStatus::HexaControlError, message)
    }
}

pub(crate) type Outcome = Result<(), Failure>;

thread_local! {
    /// The last failure's message on this thread (a C string, kept until the next failure).
    static LAST_ERROR: RefCell<CString> = RefCell::new(CString::default());
}

fn remember(message: &str) {
    // An interior NUL cannot be passed on whole: cut the message there.
    let text = message.split('\0').next().unwrap_or_default();
    let c = CString::new(text).unwrap_or_default();
    LAST_ERROR.with(|e| *e.borrow_mut() = c);
}

/// Runs `body`, turning its failure or panic into a status (and the message kept for
/// `hexa_last_error`). Nothing allocates on success.
pub(crate) fn guard(body: impl FnOnce() -> Outcome) -> HexaStatus {
    match catch_unwind(AssertUnwindSafe(body)) {
        Ok(Ok(())) => HexaStatus::HexaOk,
        Ok(Err(f)) => {
            remember(&f.message);
            f.status
        }
        Err(payload) => {
            let what = payload
                .downcast_ref::<&str>()
                .map(|s| (*s).to_string())
                .or_else(|| payload.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "unknown".into());
            remember(&format!("internal error (a panic, caught): {what}"));
            HexaStatus::HexaPanic
        }
    }
}

/// The message of the last call on this thread that did not return `HEXA_OK` (empty if
/// none has failed). The pointer stays valid until the next failing call on the thread.
#[no_mangle]
pub extern "C" fn hexa_last_error() -> *const c_char {
    LAST_ERROR.with(|e| e.borrow().as_ptr())
}

/// The library's version, as a NUL-terminated string with static lifetime.
#[no_mangle]
pub extern "C" fn hexa_version() -> *const c_char {
    concat!(env!("CARGO_PKG_VERSION"), "\0").as_ptr().cast()
}

/// The object `p` points at, named `name` in the error if null.
pub(crate) fn object<'a, T>(p: *const T, name: &str) -> Result<&'a T, Failure> {
    // SAFETY: the caller passes a pointer from this library's `_new` (documented per
    // function); null is checked here, anything else is the caller's contract.
    unsafe { p.as_ref() }.ok_or_else(|| null(name))
}

/// The object `p` points at, mutably.
pub(crate) fn object_mut<'a, T>(p: *mut T, name: &str) -> Result<&'a mut T, Failure> {
    // SAFETY: as `object`; a handle is used by one thread at a time (its contract).
    unsafe { p.as_mut() }.ok_or_else(|| null(name))
}

pub(crate) fn null(name: &str) -> Failure {
    Failure::new(
        HexaStatus::HexaNullArgument,
        format!("{name}: null pointer"),
    )
}

/// `N` doubles read from `p`, every one finite.
pub(crate) fn finite_array<const N: usize>(p: *const f64, name: &str) -> Result<[f64; N], Failure> {
    let a = array::<N>(p, name)?;
    match a.iter().position(|v| !v.is_finite()) {
        Some(i) => Err(Failure::invalid(format!(
            "{name}[{i}]: {}: must be finite",
            a[i]
        ))),
        None => Ok(a),
    }
}

/// `N` doubles read from `p`.
pub(crate) fn array<const N: usize>(p: *const f64, name: &str) -> Result<[f64; N], Failure> {
    if p.is_null() {
        return Err(null(name));
    }
    // SAFETY: non-null, and the caller's contract is `N` readable doubles (the header
    // gives every array's length); read unaligned-safe as a copy.
    Ok(unsafe { std::ptr::read_unaligned(p.cast::<[f64; N]>()) })
}

/// Writes `values` to `p`.
pub(crate) fn write(p: *mut f64, name: &str, values: &[f64]) -> Outcome {
    if p.is_null() {
        return Err(null(name));
    }
    // SAFETY: non-null; the caller's contract is room for `values.len()` doubles.
    unsafe { std::ptr::copy_nonoverlapping(values.as_ptr(), p, values.len()) };
    Ok(())
}

/// Writes `value` to `p` when `p` is not null (an optional output).
pub(crate) fn write_optional<T>(p: *mut T, value: T) {
    // SAFETY: null is skipped; otherwise the caller's contract is room for one `T`.
    if let Some(slot) = unsafe { p.as_mut() } {
        *slot = value;
    }
}

/// A NUL-terminated UTF-8 string.
pub(crate) fn text<'a>(p: *const c_char, name: &str) -> Result<&'a str, Failure> {
    if p.is_null() {
        return Err(null(name));
    }
    // SAFETY: non-null; the caller's contract is a NUL-terminated string.
    unsafe { CStr::from_ptr(p) }
        .to_str()
        .map_err(|e| Failure::invalid(format!("{name}: not UTF-8: {e}")))
}

/// Hands a new object to C through `out`.
pub(crate) fn give<T>(out: *mut *mut T, value: T) -> Outcome {
    let slot = object_mut(out, "out")?;
    *slot = Box::into_raw(Box::new(value));
    Ok(())
}

/// Takes back an object given by [`give`] and drops it; null is ignored.
pub(crate) fn take_back<T>(p: *mut T) {
    if !p.is_null() {
        // A panic in a destructor must not cross into C either.
        let _ = catch_unwind(AssertUnwindSafe(|| {
            // SAFETY: `p` came from `give` (`Box::into_raw`) and is freed once (contract).
            drop(unsafe { Box::from_raw(p) });
        }));
    }
}

/// The rotor index (0-based) of a rotor numbered 1..=n, as problem files number them.
pub(crate) fn rotor_index(rotor: u32, n: usize) -> Result<usize, Failure> {
    usize::try_from(rotor)
        .ok()
        .filter(|r| (1..=n).contains(r))
        .map(|r| r - 1)
        .ok_or_else(|| Failure::invalid(format!("rotor: {rotor}: must be within 1..{n}")))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn last() -> String {
        // SAFETY: the pointer is the thread's message, valid until the next failure.
        unsafe { CStr::from_ptr(hexa_last_error()) }
            .to_string_lossy()
            .into_owned()
    }

    #[test]
    fn a_panic_is_caught_at_the_boundary_and_named() {
        let s = guard(|| panic!("index 7 out of range"));
        assert_eq!(s, HexaStatus::HexaPanic);
        assert_eq!(
            last(),
            "internal error (a panic, caught): index 7 out of range"
        );
        let s = guard(|| -> Outcome {
            let v: Vec<u8> = Vec::new();
            let i = v.len() + 3;
            Err(Failure::invalid(v[i]))
        });
        assert_eq!(s, HexaStatus::HexaPanic);
        assert!(last().contains("index out of bounds"), "{}", last());
    }

    #[test]
    fn a_destructor_that_panics_does_not_unwind_into_c() {
        struct Bad;
        impl Drop for Bad {
            fn drop(&mut self) {
                panic!("in drop");
            }
        }
        take_back(Box::into_raw(Box::new(Bad)));
    }

    #[test]
    fn a_message_with_a_nul_is_cut_there_and_success_keeps_the_last_failure() {
        let s = guard(|| Err(Failure::invalid("first\0second")));
        assert_eq!(s, HexaStatus::HexaInvalidArgument);
        assert_eq!(last(), "first");
        assert_eq!(guard(|| Ok(())), HexaStatus::HexaOk);
        assert_eq!(last(), "first");
    }
}
