mod ffi;
pub fn occt_version() -> String { ffi::ffi::occt_version() }
