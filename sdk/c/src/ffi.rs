//! The C ABI of `maglev_controller.h`: the exported functions, and the calls of
//! the caller's callbacks. The only module of the crate with `unsafe`: each
//! pointer from C is checked for NULL and read once; the callbacks are the
//! caller's code, called with pointers that live through the call.
#![allow(unsafe_code)]

use std::ffi::{CStr, CString, OsString, c_char, c_int, c_void};
use std::os::unix::ffi::OsStringExt as _;

use anyhow::{Context, Result, bail};
use maglev_controller::{Controller, ControllerSettings, Setup, serve_machine_with};
use maglev_types::{
    ActuatorCommand, CONTRACT_VERSION, SensorFrame,
    mb::{MbDamperCommand, MbSensorFrame},
    runner,
};

use crate::config::{Config, Lookup};
use crate::{CMachine, ConeView};

/// `MAGLEV_OK`.
pub const OK: c_int = 0;
/// `MAGLEV_ERR_MISSING`.
pub const ERR_MISSING: c_int = 1;
/// `MAGLEV_ERR_TYPE`.
pub const ERR_TYPE: c_int = 2;
/// `MAGLEV_ERR_ARG`.
pub const ERR_ARG: c_int = 3;

/// `maglev_setup`.
#[repr(C)]
#[derive(Debug)]
pub struct RawSetup {
    contract_version: u64,
    machine: *const c_char,
    mode: *const c_char,
    rate_hz: f64,
    period_s: f64,
    gravity_m_s2: f64,
    seed: u64,
    config_path: *const c_char,
    config: *const Config,
    cone: *const ConeView,
}

/// `maglev_controller` (`F`, `C`: the cone machine's frame and command) and
/// `maglev_mb_controller` (the MB motor's).
#[repr(C)]
#[derive(Debug)]
pub struct RawController<F, C> {
    contract_version: u64,
    name: *const c_char,
    user: *mut c_void,
    setup: Option<unsafe extern "C" fn(*mut c_void, *const RawSetup) -> c_int>,
    step: Option<StepFn<F, C>>,
    reset: Option<unsafe extern "C" fn(*mut c_void)>,
    align: Option<unsafe extern "C" fn(*mut c_void, *const C) -> c_int>,
}

// Hand-written: a derive would ask `F: Clone, C: Clone` of the payloads the
// struct only points to.
impl<F, C> Clone for RawController<F, C> {
    fn clone(&self) -> Self {
        *self
    }
}
impl<F, C> Copy for RawController<F, C> {}

/// The step callback.
type StepFn<F, C> = unsafe extern "C" fn(*mut c_void, *const F, *mut C) -> c_int;

// The layouts maglev_controller.h declares (pointers of 8 bytes: the x86-64 and
// aarch64 Linux ABIs).
const _: () = assert!(std::mem::size_of::<RawSetup>() == 80);
const _: () = assert!(std::mem::size_of::<RawController<SensorFrame, ActuatorCommand>>() == 56);

/// What the pointers of the setup point to, owned by the controller so that
/// they live until `maglev_serve` returns.
#[derive(Debug)]
struct Owned {
    config: Config,
    cone: Option<ConeView>,
    machine: CString,
    mode: CString,
    config_path: Option<CString>,
}

impl Owned {
    fn of<M: CMachine>(setup: &Setup<'_, M::Settings>) -> Result<Owned> {
        let path = setup
            .config_path
            .map(|p| CString::new(p.as_os_str().as_encoded_bytes()))
            .transpose()
            .context("the config path holds a NUL byte")?;
        Ok(Owned {
            config: Config::of(setup)?,
            cone: M::cone(setup.controller)?,
            machine: CString::new(M::DESC.name).context("the machine's name")?,
            mode: CString::new(setup.run.mode.as_str()).context("the mode's name")?,
            config_path: path,
        })
    }

    fn raw(&self, rate_hz: f64, seed: u64) -> RawSetup {
        RawSetup {
            contract_version: u64::from(CONTRACT_VERSION),
            machine: self.machine.as_ptr(),
            mode: self.mode.as_ptr(),
            rate_hz,
            period_s: 1.0 / rate_hz,
            gravity_m_s2: maglev_model::config::GRAVITY_M_S2,
            seed,
            config_path: self
                .config_path
                .as_ref()
                .map_or(std::ptr::null(), |p| p.as_ptr()),
            config: &self.config,
            cone: self
                .cone
                .as_ref()
                .map_or(std::ptr::null(), |c| c as *const ConeView),
        }
    }
}

/// A controller made of C callbacks.
struct CController<M: CMachine> {
    raw: RawController<M::Sensor, M::Command>,
    step: StepFn<M::Sensor, M::Command>,
    name: String,
    failure: Option<String>,
    /// Kept alive for the pointers the setup handed out.
    _owned: Box<Owned>,
}

impl<M: CMachine> Controller<M> for CController<M> {
    fn step(&mut self, frame: &M::Sensor) -> M::Command {
        let mut cmd = M::Command::default();
        // SAFETY: the caller's callback, with its own user pointer, a frame and a
        // command that live through the call (the contract of maglev_serve).
        let rc = unsafe { (self.step)(self.raw.user, frame, &mut cmd) };
        if rc != OK && self.failure.is_none() {
            self.failure = Some(format!("the step callback returned error code {rc}"));
        }
        cmd
    }

    fn reset(&mut self) {
        if let Some(f) = self.raw.reset {
            // SAFETY: the caller's callback with its user pointer.
            unsafe { f(self.raw.user) };
        }
    }

    fn align(&mut self, applied: &M::Command) -> bool {
        // SAFETY: the caller's callback, with its user pointer and a command that
        // lives through the call.
        self.raw
            .align
            .is_some_and(|f| unsafe { f(self.raw.user, applied) } != 0)
    }

    fn failure(&self) -> Option<&str> {
        self.failure.as_deref()
    }

    fn name(&self) -> &str {
        &self.name
    }
}

/// The controller of `raw`, its setup callback called.
fn build<M: CMachine>(
    raw: RawController<M::Sensor, M::Command>,
    step: StepFn<M::Sensor, M::Command>,
    name: String,
    setup: &Setup<'_, M::Settings>,
) -> Result<CController<M>> {
    let owned = Box::new(Owned::of::<M>(setup)?);
    if let Some(f) = raw.setup {
        let s = owned.raw(setup.controller.rate_hz(), setup.run.seed);
        // SAFETY: the caller's callback, with its user pointer and a setup whose
        // pointers live in `owned`, which the controller keeps.
        let rc = unsafe { f(raw.user, &s) };
        if rc != OK {
            bail!("the setup callback of `{name}` returned error code {rc}");
        }
    }
    Ok(CController {
        raw,
        step,
        name,
        failure: None,
        _owned: owned,
    })
}

/// The command line of a C `main`.
///
/// # Safety
/// `argv` is NULL or holds `argc` pointers, each NULL or a NUL-terminated string.
unsafe fn args(argc: c_int, argv: *const *const c_char) -> Vec<OsString> {
    let n = usize::try_from(argc).unwrap_or(0);
    let mut out = Vec::with_capacity(n.max(1));
    if !argv.is_null() {
        for i in 0..n {
            // SAFETY: `argv` holds `argc` pointers (the caller's promise).
            let p = unsafe { *argv.add(i) };
            // SAFETY: each is NULL or a NUL-terminated string.
            if let Some(s) = unsafe { cstr_bytes(p) } {
                out.push(OsString::from_vec(s.to_vec()));
            }
        }
    }
    if out.is_empty() {
        out.push("c-controller".into());
    }
    out
}

/// The bytes of a NUL-terminated string, or `None` for NULL.
///
/// # Safety
/// `p` is NULL or points to a NUL-terminated string.
unsafe fn cstr_bytes<'a>(p: *const c_char) -> Option<&'a [u8]> {
    // SAFETY: non-NULL here, NUL-terminated by the caller's promise.
    (!p.is_null()).then(|| unsafe { CStr::from_ptr(p) }.to_bytes())
}

/// The whole service for the C controller at `raw`: the exit status.
///
/// # Safety
/// `raw` is NULL or points to a controller that lives through the call, whose
/// callbacks may be called with its user pointer; `argv` as for [`args`].
unsafe fn serve<M: CMachine>(
    raw: *const RawController<M::Sensor, M::Command>,
    argc: c_int,
    argv: *const *const c_char,
) -> c_int {
    // SAFETY: the caller's promise on `argv`.
    let args = unsafe { args(argc, argv) };
    let prog = std::path::Path::new(&args[0]).file_name().map_or_else(
        || "c-controller".into(),
        |f| f.to_string_lossy().into_owned(),
    );
    // SAFETY: NULL or a live controller (the caller's promise).
    let Some(raw) = (unsafe { raw.as_ref() }).copied() else {
        eprintln!("{prog}: error: maglev_serve was given a NULL controller");
        return 2;
    };
    if raw.contract_version != u64::from(CONTRACT_VERSION) {
        eprintln!(
            "{prog}: error: the controller was built against contract version {} (its \
             maglev_controller.h), this libmaglev_c speaks version {CONTRACT_VERSION}: rebuild \
             it against this library's sdk/c headers",
            raw.contract_version
        );
        return 2;
    }
    let Some(step) = raw.step else {
        eprintln!(
            "{prog}: error: the controller has no step callback (maglev_controller.step is NULL)"
        );
        return 2;
    };
    // SAFETY: NULL or a NUL-terminated string (the header's contract).
    let name = unsafe { cstr_bytes(raw.name) }.map_or_else(
        || "c controller".into(),
        |b| String::from_utf8_lossy(b).into_owned(),
    );
    let run = move || {
        serve_machine_with::<M, M::Settings, _, _>(args, runner::C, |s| {
            build::<M>(raw, step, name, s)
        })
    };
    match std::panic::catch_unwind(std::panic::AssertUnwindSafe(run)) {
        Ok(code) => c_int::from(code),
        Err(_) => {
            eprintln!(
                "{prog}: error: the runner failed (an internal panic); this is a bug of maglev-c"
            );
            2
        }
    }
}

/// `maglev_serve`.
///
/// # Safety
/// `controller` is NULL or a live `maglev_controller`; `argv` as C's `main` has it.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn maglev_serve(
    controller: *const RawController<SensorFrame, ActuatorCommand>,
    argc: c_int,
    argv: *const *const c_char,
) -> c_int {
    // SAFETY: forwarded from the caller.
    unsafe { serve::<maglev_types::Cone>(controller, argc, argv) }
}

/// `maglev_serve_mb`.
///
/// # Safety
/// As [`maglev_serve`], with a `maglev_mb_controller`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn maglev_serve_mb(
    controller: *const RawController<MbSensorFrame, MbDamperCommand>,
    argc: c_int,
    argv: *const *const c_char,
) -> c_int {
    // SAFETY: forwarded from the caller.
    unsafe { serve::<maglev_types::MbMotorMachine>(controller, argc, argv) }
}

/// `maglev_contract_version`.
#[unsafe(no_mangle)]
pub extern "C" fn maglev_contract_version() -> u64 {
    u64::from(CONTRACT_VERSION)
}

/// The code of a lookup's outcome, its value written to `out`.
///
/// # Safety
/// `out` is non-NULL and points to a `T`.
unsafe fn code<T>(r: Result<T, Lookup>, out: *mut T) -> c_int {
    match r {
        Ok(v) => {
            // SAFETY: the caller's promise.
            unsafe { out.write(v) };
            OK
        }
        Err(Lookup::Missing) => ERR_MISSING,
        Err(Lookup::Type) => ERR_TYPE,
    }
}

/// The config and key of a lookup, `None` if either is NULL or the key is not UTF-8.
///
/// # Safety
/// `config` is NULL or from a setup; `key` NULL or NUL-terminated.
unsafe fn lookup<'a>(config: *const Config, key: *const c_char) -> Option<(&'a Config, &'a str)> {
    // SAFETY: NULL or the setup's config, alive until maglev_serve returns.
    let c = unsafe { config.as_ref() }?;
    // SAFETY: NULL or NUL-terminated.
    let k = std::str::from_utf8(unsafe { cstr_bytes(key) }?).ok()?;
    Some((c, k))
}

/// `maglev_config_f64`.
///
/// # Safety
/// `config` from a setup (or NULL), `key` a NUL-terminated string (or NULL),
/// `out` a double (or NULL).
#[unsafe(no_mangle)]
pub unsafe extern "C" fn maglev_config_f64(
    config: *const Config,
    key: *const c_char,
    out: *mut f64,
) -> c_int {
    // SAFETY: the caller's promise.
    match unsafe { lookup(config, key) } {
        // SAFETY: `out` is non-NULL and a double (the caller's promise).
        Some((c, k)) if !out.is_null() => unsafe { code(c.f64(k), out) },
        _ => ERR_ARG,
    }
}

/// `maglev_config_bool`.
///
/// # Safety
/// As [`maglev_config_f64`], `out` an int.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn maglev_config_bool(
    config: *const Config,
    key: *const c_char,
    out: *mut c_int,
) -> c_int {
    // SAFETY: the caller's promise.
    match unsafe { lookup(config, key) } {
        // SAFETY: `out` is non-NULL and an int (the caller's promise).
        Some((c, k)) if !out.is_null() => unsafe { code(c.bool(k).map(c_int::from), out) },
        _ => ERR_ARG,
    }
}

/// Writes `v` to the C array `out` of `N` doubles.
///
/// # Safety
/// `out` is non-NULL and points to `N` doubles.
unsafe fn write_array<const N: usize>(out: *mut f64, v: [f64; N]) {
    // SAFETY: the caller's promise.
    unsafe { out.cast::<[f64; N]>().write_unaligned(v) };
}

/// `maglev_cone_pose`.
///
/// # Safety
/// `cone` from a setup, `frame` a sensor frame, `pose` 5 doubles (each may be NULL).
#[unsafe(no_mangle)]
pub unsafe extern "C" fn maglev_cone_pose(
    cone: *const ConeView,
    frame: *const SensorFrame,
    pose: *mut f64,
) -> c_int {
    // SAFETY: NULL or valid (the caller's promise).
    let (Some(c), Some(f)) = (unsafe { cone.as_ref() }, unsafe { frame.as_ref() }) else {
        return ERR_ARG;
    };
    if pose.is_null() {
        return ERR_ARG;
    }
    // SAFETY: `pose` holds 5 doubles.
    unsafe { write_array(pose, c.view.pose(f)) };
    OK
}

/// `maglev_cone_currents`.
///
/// # Safety
/// `cone` from a setup, `wrench` 5 doubles, `command` a command (each may be NULL).
#[unsafe(no_mangle)]
pub unsafe extern "C" fn maglev_cone_currents(
    cone: *const ConeView,
    wrench: *const f64,
    command: *mut ActuatorCommand,
) -> c_int {
    // SAFETY: NULL or valid (the caller's promise).
    let (Some(c), Some(cmd)) = (unsafe { cone.as_ref() }, unsafe { command.as_mut() }) else {
        return ERR_ARG;
    };
    if wrench.is_null() {
        return ERR_ARG;
    }
    // SAFETY: `wrench` holds 5 doubles.
    let w = unsafe { wrench.cast::<[f64; 5]>().read_unaligned() };
    let currents = c.view.currents(&w);
    cmd.control_currents_a = currents.lateral_a;
    cmd.axial_imbalance_a = currents.axial_imbalance_a;
    if currents.limited {
        cmd.status |= maglev_types::status::CURRENT_LIMITED;
    }
    OK
}

/// `maglev_cone_wrench`.
///
/// # Safety
/// `cone` from a setup, `command` a command, `wrench` 5 doubles (each may be NULL).
#[unsafe(no_mangle)]
pub unsafe extern "C" fn maglev_cone_wrench(
    cone: *const ConeView,
    command: *const ActuatorCommand,
    wrench: *mut f64,
) -> c_int {
    // SAFETY: NULL or valid (the caller's promise).
    let (Some(c), Some(cmd)) = (unsafe { cone.as_ref() }, unsafe { command.as_ref() }) else {
        return ERR_ARG;
    };
    if wrench.is_null() {
        return ERR_ARG;
    }
    // SAFETY: `wrench` holds 5 doubles.
    unsafe { write_array(wrench, c.view.wrench(cmd)) };
    OK
}

/// `maglev_cone_reference`.
///
/// # Safety
/// `cone` from a setup, `pose` 5 doubles (each may be NULL).
#[unsafe(no_mangle)]
pub unsafe extern "C" fn maglev_cone_reference(
    cone: *const ConeView,
    t_s: f64,
    pose: *mut f64,
) -> c_int {
    // SAFETY: NULL or valid (the caller's promise).
    let Some(c) = (unsafe { cone.as_ref() }) else {
        return ERR_ARG;
    };
    if pose.is_null() {
        return ERR_ARG;
    }
    // SAFETY: `pose` holds 5 doubles.
    unsafe { write_array(pose, c.reference.at(t_s)) };
    OK
}
