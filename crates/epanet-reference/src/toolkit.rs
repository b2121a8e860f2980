//! EPANET's toolkit library (`libepanet2`), found and loaded at run time.
//!
//! The library is EPANET 2.2+'s own C code as the `owa-epanet` package from PyPI ships it
//! (`pip install owa-epanet`); no Python runs, the shared object is called in process. Where it
//! is found: the path in the `EPANET_LIB` environment variable, else `libepanet2.so` in the folder
//! of the `epanet` Python package (asked of `python3`).
//!
//! [`Toolkit`] holds one function pointer per toolkit call this crate makes; [`Project`] is one
//! EPANET project (one opened `.inp` file) with safe, typed wrappers of those calls.

use std::ffi::{CStr, CString, c_char, c_int, c_long, c_void};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::Arc;

use libloading::Library;

use crate::error::ReferenceError;

/// EPANET's opaque project handle (`EN_Project`).
type Handle = *mut c_void;

/// Longest ID EPANET keeps (`EN_MAXID`), plus the terminating NUL.
const ID_BUFFER: usize = 32;
/// Room for one of EPANET's error or warning messages.
const MESSAGE_BUFFER: usize = 256;

/// `EN_INITFLOW` flag of `EN_initH`: re-initialise link flows before the first solve.
pub(crate) const INIT_FLOWS: c_int = 10;
/// `EN_NOSAVE` flag of `EN_initH`: keep the last flows as the starting point.
pub(crate) const KEEP_FLOWS: c_int = 0;

/// `EN_ITERATIONS` of `EN_getstatistic`: the trials of the last hydraulic solve.
const ITERATIONS: c_int = 0;

/// Held around the toolkit call that reads `.inp` text (`EN_open`):
/// EPANET tokenises lines with C's `strtok`, whose one hidden state is shared by every thread,
/// so two projects opened at once in parallel tests corrupt each other's parse (seen as a
/// random "Error 200" with nothing in the report). Solving is per project and runs in parallel.
static TEXT_LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// Runs `call` holding [`TEXT_LOCK`] (a test that panicked while holding it does not poison it
/// for the others).
fn with_text_lock<T>(call: impl FnOnce() -> T) -> T {
    let _guard = TEXT_LOCK.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
    call()
}

/// The environment variable that names the library file directly.
pub const LIBRARY_VARIABLE: &str = "EPANET_LIB";

/// The toolkit's functions, resolved once from the loaded library.
pub(crate) struct Toolkit {
    create_project: unsafe extern "C" fn(*mut Handle) -> c_int,
    delete_project: unsafe extern "C" fn(Handle) -> c_int,
    open: unsafe extern "C" fn(Handle, *const c_char, *const c_char, *const c_char) -> c_int,
    close: unsafe extern "C" fn(Handle) -> c_int,
    open_h: unsafe extern "C" fn(Handle) -> c_int,
    init_h: unsafe extern "C" fn(Handle, c_int) -> c_int,
    run_h: unsafe extern "C" fn(Handle, *mut c_long) -> c_int,
    next_h: unsafe extern "C" fn(Handle, *mut c_long) -> c_int,
    close_h: unsafe extern "C" fn(Handle) -> c_int,
    get_count: GetInt,
    get_node_id: GetId,
    get_link_id: GetId,
    get_node_type: GetInt,
    get_link_type: GetInt,
    get_node_value: GetValue,
    get_link_value: GetValue,
    get_flow_units: unsafe extern "C" fn(Handle, *mut c_int) -> c_int,
    get_time_param: unsafe extern "C" fn(Handle, c_int, *mut c_long) -> c_int,
    get_statistic: unsafe extern "C" fn(Handle, c_int, *mut f64) -> c_int,
    get_error: unsafe extern "C" fn(c_int, *mut c_char, c_int) -> c_int,
    get_version: unsafe extern "C" fn(*mut c_int) -> c_int,
    /// Kept last: the function pointers above point into it, so it is dropped after them.
    _library: Library,
    /// The C maths library, loaded first where the toolkit does not name it itself.
    _maths: Option<Library>,
}

/// Resolves one symbol of the library as a plain function pointer.
///
/// # Safety
/// `T` must be the symbol's true C signature.
unsafe fn symbol<T: Copy>(library: &Library, path: &Path, name: &str) -> Result<T, ReferenceError> {
    // SAFETY: the caller guarantees the signature; the pointer outlives its use because the
    // `Toolkit` keeps `library` alive for as long as it holds the pointer.
    unsafe { library.get::<T>(name.as_bytes()) }.map(|symbol| *symbol).map_err(|source| ReferenceError::Symbol {
        path: path.to_path_buf(),
        name: name.to_string(),
        source,
    })
}

impl Toolkit {
    /// Finds the library ([`library_path`]) and loads it.
    pub(crate) fn load() -> Result<Arc<Toolkit>, ReferenceError> {
        let path = library_path()?;
        let maths = maths_library();
        // SAFETY: loading runs the library's initialisers; EPANET's toolkit has none beyond the C
        // runtime's.
        let library =
            unsafe { Library::new(&path) }.map_err(|source| ReferenceError::Load { path: path.clone(), source })?;
        // SAFETY: each signature below is the one in EPANET 2.2+'s `epanet2_2.h` (`long` is
        // `c_long`, `double` is `f64`, `EN_Project` a pointer).
        unsafe {
            Ok(Arc::new(Toolkit {
                create_project: symbol(&library, &path, "EN_createproject")?,
                delete_project: symbol(&library, &path, "EN_deleteproject")?,
                open: symbol(&library, &path, "EN_open")?,
                close: symbol(&library, &path, "EN_close")?,
                open_h: symbol(&library, &path, "EN_openH")?,
                init_h: symbol(&library, &path, "EN_initH")?,
                run_h: symbol(&library, &path, "EN_runH")?,
                next_h: symbol(&library, &path, "EN_nextH")?,
                close_h: symbol(&library, &path, "EN_closeH")?,
                get_count: symbol(&library, &path, "EN_getcount")?,
                get_node_id: symbol(&library, &path, "EN_getnodeid")?,
                get_link_id: symbol(&library, &path, "EN_getlinkid")?,
                get_node_type: symbol(&library, &path, "EN_getnodetype")?,
                get_link_type: symbol(&library, &path, "EN_getlinktype")?,
                get_node_value: symbol(&library, &path, "EN_getnodevalue")?,
                get_link_value: symbol(&library, &path, "EN_getlinkvalue")?,
                get_flow_units: symbol(&library, &path, "EN_getflowunits")?,
                get_time_param: symbol(&library, &path, "EN_gettimeparam")?,
                get_statistic: symbol(&library, &path, "EN_getstatistic")?,
                get_error: symbol(&library, &path, "EN_geterror")?,
                get_version: symbol(&library, &path, "EN_getversion")?,
                _library: library,
                _maths: maths,
            }))
        }
    }

    /// The toolkit's version number, e.g. 20305 for 2.3.5.
    pub(crate) fn version(&self) -> i32 {
        let mut version: c_int = 0;
        // SAFETY: writes one int.
        unsafe { (self.get_version)(&mut version) };
        version
    }

    /// EPANET's own text for an error or warning code.
    pub(crate) fn message(&self, code: i32) -> String {
        let mut buffer = [0 as c_char; MESSAGE_BUFFER];
        // SAFETY: EPANET writes at most `maxLen` characters plus NUL into the buffer.
        let status = unsafe { (self.get_error)(code, buffer.as_mut_ptr(), (MESSAGE_BUFFER - 1) as c_int) };
        if status != 0 {
            return format!("EPANET code {code}");
        }
        // SAFETY: the buffer was zeroed and EPANET NUL-terminates what it writes.
        unsafe { CStr::from_ptr(buffer.as_ptr()) }.to_string_lossy().into_owned()
    }
}

/// The C maths library, loaded with its symbols global: the `libepanet2.so` that `owa-epanet`
/// ships calls `pow`, `sqrt`, … but does not list `libm` among its needs (Python has it loaded
/// already), so a process without it fails with "undefined symbol: pow".
#[cfg(target_os = "linux")]
fn maths_library() -> Option<Library> {
    use libloading::os::unix::{Library as UnixLibrary, RTLD_GLOBAL, RTLD_NOW};
    // SAFETY: libm's initialisers are the C runtime's.
    unsafe { UnixLibrary::open(Some("libm.so.6"), RTLD_NOW | RTLD_GLOBAL) }.ok().map(Library::from)
}

/// Elsewhere the maths functions come with the C library itself.
#[cfg(not(target_os = "linux"))]
fn maths_library() -> Option<Library> {
    None
}

/// Where the toolkit library is: `EPANET_LIB`, else the `epanet` Python package's folder.
pub fn library_path() -> Result<PathBuf, ReferenceError> {
    if let Some(path) = std::env::var_os(LIBRARY_VARIABLE) {
        let path = PathBuf::from(path);
        return if path.is_file() { Ok(path) } else { Err(ReferenceError::NotFound { looked: vec![path] }) };
    }
    let asked = Command::new("python3")
        .args(["-c", "import epanet, os; print(os.path.dirname(epanet.__file__))"])
        .output()
        .ok()
        .filter(|output| output.status.success())
        .map(|output| String::from_utf8_lossy(&output.stdout).trim().to_string())
        .filter(|folder| !folder.is_empty());
    let Some(folder) = asked else { return Err(ReferenceError::NotFound { looked: Vec::new() }) };
    let path = Path::new(&folder).join(libloading::library_filename("epanet2"));
    if path.is_file() { Ok(path) } else { Err(ReferenceError::NotFound { looked: vec![path] }) }
}

/// A toolkit code split into EPANET's two kinds: 1–99 warnings, 100 and above errors.
fn check(toolkit: &Toolkit, code: c_int, call: &'static str, file: &Path) -> Result<Option<i32>, ReferenceError> {
    match code {
        0 => Ok(None),
        1..=99 => Ok(Some(code)),
        _ => Err(ReferenceError::Toolkit {
            file: file.to_path_buf(),
            call,
            code,
            message: toolkit.message(code),
            report: String::new(),
        }),
    }
}

/// EPANET's node kinds (`EN_NodeType`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NodeType {
    Junction,
    Reservoir,
    Tank,
}

/// EPANET's link kinds (`EN_LinkType`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LinkType {
    CvPipe,
    Pipe,
    Pump,
    Prv,
    Psv,
    Pbv,
    Fcv,
    Tcv,
    Gpv,
    Pcv,
}

/// One opened EPANET project. Closed and deleted on drop.
pub(crate) struct Project {
    toolkit: Arc<Toolkit>,
    handle: Handle,
    /// The `.inp` file, for error messages.
    file: PathBuf,
    /// EPANET's report file: EPANET writes to stdout without one, and its input errors land here.
    report: PathBuf,
    hydraulics_open: bool,
}

impl Project {
    /// `EN_createproject` + `EN_open` of an `.inp` file, with a scratch report file.
    pub(crate) fn open(toolkit: Arc<Toolkit>, file: &Path) -> Result<Project, ReferenceError> {
        let report = scratch_report_path();
        let as_c = |path: &Path| {
            CString::new(path.to_string_lossy().into_owned())
                .map_err(|_| ReferenceError::Path { path: path.to_path_buf() })
        };
        let (inp, rpt, out) = (as_c(file)?, as_c(&report)?, CString::default());
        let mut handle: Handle = std::ptr::null_mut();
        // SAFETY: writes one handle.
        let created = unsafe { (toolkit.create_project)(&mut handle) };
        check(&toolkit, created, "EN_createproject", file)?;
        let project = Project { toolkit, handle, file: file.to_path_buf(), report, hydraulics_open: false };
        // SAFETY: the strings are NUL-terminated and live across the call.
        let opened = with_text_lock(|| unsafe {
            (project.toolkit.open)(project.handle, inp.as_ptr(), rpt.as_ptr(), out.as_ptr())
        });
        project.check(opened, "EN_open").map_err(|error| project.with_report(error))?;
        Ok(project)
    }

    fn check(&self, code: c_int, call: &'static str) -> Result<Option<i32>, ReferenceError> {
        check(&self.toolkit, code, call, &self.file)
    }

    /// Adds what EPANET wrote into its report file (input errors name line and section there).
    fn with_report(&self, error: ReferenceError) -> ReferenceError {
        match error {
            ReferenceError::Toolkit { file, call, code, message, .. } => {
                let report = std::fs::read_to_string(&self.report).unwrap_or_default();
                let report = report.lines().filter(|line| line.contains("Error")).collect::<Vec<_>>().join("\n");
                ReferenceError::Toolkit { file, call, code, message, report }
            }
            other => other,
        }
    }

    pub(crate) fn toolkit(&self) -> &Toolkit {
        &self.toolkit
    }

    /// `EN_openH`.
    pub(crate) fn open_hydraulics(&mut self) -> Result<(), ReferenceError> {
        // SAFETY: valid open project.
        let code = unsafe { (self.toolkit.open_h)(self.handle) };
        self.check(code, "EN_openH")?;
        self.hydraulics_open = true;
        Ok(())
    }

    /// `EN_initH` with [`INIT_FLOWS`] or [`KEEP_FLOWS`]: tanks back to their initial levels, the
    /// clock back to 0.
    pub(crate) fn init_hydraulics(&mut self, flag: c_int) -> Result<Option<i32>, ReferenceError> {
        // SAFETY: valid project with hydraulics open.
        let code = unsafe { (self.toolkit.init_h)(self.handle, flag) };
        self.check(code, "EN_initH")
    }

    /// `EN_runH`: solves at the current time; the time (s) and a warning code, if any.
    pub(crate) fn run_hydraulics(&mut self) -> Result<(f64, Option<i32>), ReferenceError> {
        let mut time: c_long = 0;
        // SAFETY: writes one long.
        let code = unsafe { (self.toolkit.run_h)(self.handle, &mut time) };
        Ok((time as f64, self.check(code, "EN_runH")?))
    }

    /// `EN_nextH`: advances the clock; the step taken (s, 0 at the end) and a warning code, if any.
    pub(crate) fn next_hydraulics(&mut self) -> Result<(f64, Option<i32>), ReferenceError> {
        let mut step: c_long = 0;
        // SAFETY: writes one long.
        let code = unsafe { (self.toolkit.next_h)(self.handle, &mut step) };
        Ok((step as f64, self.check(code, "EN_nextH")?))
    }

    /// `EN_getcount`.
    pub(crate) fn count(&self, object: c_int) -> Result<usize, ReferenceError> {
        let count = self.int(object, "EN_getcount", self.toolkit.get_count)?;
        Ok(usize::try_from(count).unwrap_or(0))
    }

    /// One int that `getter` writes for `argument` (an object code or an index from 1).
    fn int(&self, argument: c_int, call: &'static str, getter: GetInt) -> Result<c_int, ReferenceError> {
        let mut value: c_int = 0;
        // SAFETY: writes one int.
        let code = unsafe { getter(self.handle, argument, &mut value) };
        self.check(code, call)?;
        Ok(value)
    }

    /// One property of a node or link (index from 1) that `getter` writes, in the file's units.
    fn value(
        &self,
        index: usize,
        property: c_int,
        call: &'static str,
        getter: GetValue,
    ) -> Result<f64, ReferenceError> {
        let mut value = 0.0;
        // SAFETY: writes one double.
        let code = unsafe { getter(self.handle, index as c_int, property, &mut value) };
        self.check(code, call)?;
        Ok(value)
    }

    fn id(&self, index: usize, call: &'static str, getter: GetId) -> Result<String, ReferenceError> {
        let mut buffer = [0 as c_char; ID_BUFFER];
        // SAFETY: EPANET writes at most EN_MAXID characters plus NUL.
        let code = unsafe { getter(self.handle, index as c_int, buffer.as_mut_ptr()) };
        self.check(code, call)?;
        // SAFETY: zeroed buffer, NUL-terminated by EPANET.
        Ok(unsafe { CStr::from_ptr(buffer.as_ptr()) }.to_string_lossy().into_owned())
    }

    /// `EN_getnodeid` (index from 1).
    pub(crate) fn node_id(&self, index: usize) -> Result<String, ReferenceError> {
        self.id(index, "EN_getnodeid", self.toolkit.get_node_id)
    }

    /// `EN_getlinkid` (index from 1).
    pub(crate) fn link_id(&self, index: usize) -> Result<String, ReferenceError> {
        self.id(index, "EN_getlinkid", self.toolkit.get_link_id)
    }

    /// `EN_getnodetype` (index from 1).
    pub(crate) fn node_type(&self, index: usize) -> Result<NodeType, ReferenceError> {
        Ok(match self.int(index as c_int, "EN_getnodetype", self.toolkit.get_node_type)? {
            0 => NodeType::Junction,
            1 => NodeType::Reservoir,
            _ => NodeType::Tank,
        })
    }

    /// `EN_getlinktype` (index from 1).
    pub(crate) fn link_type(&self, index: usize) -> Result<LinkType, ReferenceError> {
        Ok(match self.int(index as c_int, "EN_getlinktype", self.toolkit.get_link_type)? {
            0 => LinkType::CvPipe,
            1 => LinkType::Pipe,
            2 => LinkType::Pump,
            3 => LinkType::Prv,
            4 => LinkType::Psv,
            5 => LinkType::Pbv,
            6 => LinkType::Fcv,
            7 => LinkType::Tcv,
            8 => LinkType::Gpv,
            _ => LinkType::Pcv,
        })
    }

    /// `EN_getnodevalue` (index from 1), in the file's units.
    pub(crate) fn node_value(&self, index: usize, property: c_int) -> Result<f64, ReferenceError> {
        self.value(index, property, "EN_getnodevalue", self.toolkit.get_node_value)
    }

    /// `EN_getlinkvalue` (index from 1), in the file's units.
    pub(crate) fn link_value(&self, index: usize, property: c_int) -> Result<f64, ReferenceError> {
        self.value(index, property, "EN_getlinkvalue", self.toolkit.get_link_value)
    }

    /// `EN_getflowunits`: EPANET's code (0 = CFS … 10 = CMS).
    pub(crate) fn flow_units_code(&self) -> Result<i32, ReferenceError> {
        let mut units: c_int = 0;
        // SAFETY: writes one int.
        let code = unsafe { (self.toolkit.get_flow_units)(self.handle, &mut units) };
        self.check(code, "EN_getflowunits")?;
        Ok(units)
    }

    /// `EN_gettimeparam` (s).
    pub(crate) fn time_parameter(&self, parameter: c_int) -> Result<f64, ReferenceError> {
        let mut value: c_long = 0;
        // SAFETY: writes one long.
        let code = unsafe { (self.toolkit.get_time_param)(self.handle, parameter, &mut value) };
        self.check(code, "EN_gettimeparam")?;
        Ok(value as f64)
    }

    /// `EN_getstatistic(EN_ITERATIONS)`: the Newton trials of the last `EN_runH`.
    pub(crate) fn trials(&self) -> Result<usize, ReferenceError> {
        let mut value = 0.0;
        // SAFETY: writes one double.
        let code = unsafe { (self.toolkit.get_statistic)(self.handle, ITERATIONS, &mut value) };
        self.check(code, "EN_getstatistic")?;
        Ok(value.max(0.0).round() as usize)
    }
}

type GetId = unsafe extern "C" fn(Handle, c_int, *mut c_char) -> c_int;
type GetInt = unsafe extern "C" fn(Handle, c_int, *mut c_int) -> c_int;
type GetValue = unsafe extern "C" fn(Handle, c_int, c_int, *mut f64) -> c_int;

impl Drop for Project {
    fn drop(&mut self) {
        // SAFETY: the handle came from EN_createproject and is released exactly once here.
        unsafe {
            if self.hydraulics_open {
                (self.toolkit.close_h)(self.handle);
            }
            (self.toolkit.close)(self.handle);
            (self.toolkit.delete_project)(self.handle);
        }
        let _ = std::fs::remove_file(&self.report);
    }
}

/// A report file name no other project in this process or another uses at the same time.
fn scratch_report_path() -> PathBuf {
    use std::sync::atomic::{AtomicUsize, Ordering};
    static NEXT: AtomicUsize = AtomicUsize::new(0);
    let n = NEXT.fetch_add(1, Ordering::Relaxed);
    std::env::temp_dir().join(format!("epanet-reference-{}-{n}.rpt", std::process::id()))
}
