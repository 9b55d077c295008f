//! Outside maturin (cargo's own builds of the workspace) the module links libpython: give the
//! linker its folder, wherever this Python keeps it. Under maturin this does nothing.
fn main() {
    pyo3_build_config::add_libpython_rpath_link_args();
}
