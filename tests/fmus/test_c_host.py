"""The FMUs in a plain C host: a C program (compiled here) dlopens each FMU's binary with no Python
in its process, no LD_PRELOAD, no PYTHONPATH, no PYTHONHOME and no VIRTUAL_ENV. The shim loads the
interpreter library and starts the environment recorded at build (fmus/build.py); the C host flies
1 s of Task 1 with both FMUs (Gauss-Seidel, as verification.loops.cosim) and every recorded output equals
verification.loops.cosim.run_cosim (fmpy, in this process) bit for bit. A missing environment, package
or library gives NULL from fmi2Instantiate and a logged message naming it, never a crash.
Real FMUs, DART, pinocchio and OSQP: no mocks."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description

from controller.params import ControllerParams
from fmus.build import ENV_LIBPYTHON, ENV_PYTHON, PYTHON_RECORD
from fmus.plant_fmu import start_values
from verification.loops.closed_loop import loop_setup
from verification.loops.cosim import controller_parameters, run_cosim
from verification.loops.fmu_instance import MAT3, XYZ, FmuInstance, var_names

FMI2_INSTANTIATE_NULL = 3  # the C host's exit code when fmi2Instantiate returned NULL
DURATION = 1.0

HOST_C = r'''/* A plain C co-simulation master for FMI 2.0 CS FMUs, with no Python in its process. It reads
 * commands from stdin, one per line (SLOT is 0 or 1):
 *   load SLOT MODEL_ID DIR          dlopen DIR/binaries/linux64/MODEL_ID.so (RTLD_NOW | RTLD_LOCAL)
 *   instantiate SLOT NAME GUID URI [log]  fmi2Instantiate (co-simulation, resources at URI; loggingOn
 *                                   with "log")
 *   setup SLOT                      fmi2SetupExperiment(no tolerance, start 0, no stop time)
 *   R|I|B SLOT VR VALUE             fmi2SetReal (C99 hex float) / SetInteger / SetBoolean
 *   S SLOT VR TEXT                  fmi2SetString (the rest of the line)
 *   init SLOT                       fmi2EnterInitializationMode, fmi2ExitInitializationMode
 *   conn SLOT VR DST_VR             output VR of SLOT feeds input DST_VR of the other slot
 *   rec SLOT VR                     a Real output of SLOT recorded every step
 *   gs CTRL PLANT H N OUT_FILE      the Gauss-Seidel loop below; recorded rows to OUT_FILE
 *   free SLOT                       fmi2Terminate, fmi2FreeInstance
 * Gauss-Seidel, k = 0..N, t = k*H: controller inputs <- plant outputs at t; controller DoStep(t, H);
 * row k = the plant's recorded outputs at t, then the controller's after its step (raw doubles);
 * for k < N: plant inputs <- controller outputs, plant DoStep(t, H). Exit codes: 0 done, 2 bad
 * script, 3 fmi2Instantiate returned NULL, 4 an FMI call failed. The FMUs' log messages go to
 * stdout as "LOG [status] instance category: message". */
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

#define MAX_VARS 1024

typedef struct {
    void* lib;
    fmi2Component c;
    fmi2InstantiateTYPE* Instantiate;
    fmi2FreeInstanceTYPE* FreeInstance;
    fmi2SetupExperimentTYPE* SetupExperiment;
    fmi2EnterInitializationModeTYPE* EnterInitializationMode;
    fmi2ExitInitializationModeTYPE* ExitInitializationMode;
    fmi2TerminateTYPE* Terminate;
    fmi2GetRealTYPE* GetReal;
    fmi2SetRealTYPE* SetReal;
    fmi2SetIntegerTYPE* SetInteger;
    fmi2SetBooleanTYPE* SetBoolean;
    fmi2SetStringTYPE* SetString;
    fmi2DoStepTYPE* DoStep;
    size_t n_rec;
    fmi2ValueReference rec[MAX_VARS];
} Fmu;

static Fmu fmus[2];
/* connections, in order: source slot, source vr, destination vr (destination = the other slot) */
static size_t n_conn[2];
static fmi2ValueReference conn_src[2][MAX_VARS], conn_dst[2][MAX_VARS];

static void logger(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status, fmi2String category,
                   fmi2String message, ...)
{
    (void)env;
    va_list ap;
    va_start(ap, message);
    printf("LOG [%d] %s %s: ", (int)status, instance ? instance : "?", category ? category : "");
    vprintf(message, ap);
    printf("\n");
    fflush(stdout);
    va_end(ap);
}

static const fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};

static void check(fmi2Status s, const char* what)
{
    if (s != fmi2OK) {
        printf("FAILED %s: status %d\n", what, (int)s);
        exit(4);
    }
}

#define SYM(f, name)                                                                   \
    if (!(f->name = (fmi2##name##TYPE*)dlsym(f->lib, "fmi2" #name))) {                \
        printf("FAILED no symbol fmi2" #name "\n");                                    \
        exit(2);                                                                       \
    }

static void run_gs(Fmu* ctrl, Fmu* plant, int ci, int pi, double h, long n, const char* out_file)
{
    FILE* out = fopen(out_file, "wb");
    if (!out) {
        printf("FAILED cannot write %s\n", out_file);
        exit(2);
    }
    static fmi2Real to_ctrl[MAX_VARS], to_plant[MAX_VARS], rec[MAX_VARS];
    /* the plant's outputs at t = 0 */
    check(plant->GetReal(plant->c, conn_src[pi], n_conn[pi], to_ctrl), "plant fmi2GetReal");
    check(plant->GetReal(plant->c, plant->rec, plant->n_rec, rec), "plant fmi2GetReal (recorded)");
    for (long k = 0; k <= n; ++k) {
        double t = (double)k * h;
        check(ctrl->SetReal(ctrl->c, conn_dst[pi], n_conn[pi], to_ctrl), "controller fmi2SetReal");
        check(ctrl->DoStep(ctrl->c, t, h, fmi2True), "controller fmi2DoStep");
        check(ctrl->GetReal(ctrl->c, conn_src[ci], n_conn[ci], to_plant), "controller fmi2GetReal");
        fwrite(rec, sizeof(fmi2Real), plant->n_rec, out);
        check(ctrl->GetReal(ctrl->c, ctrl->rec, ctrl->n_rec, rec), "controller fmi2GetReal (recorded)");
        fwrite(rec, sizeof(fmi2Real), ctrl->n_rec, out);
        if (k < n) {
            check(plant->SetReal(plant->c, conn_dst[ci], n_conn[ci], to_plant), "plant fmi2SetReal");
            check(plant->DoStep(plant->c, t, h, fmi2True), "plant fmi2DoStep");
            check(plant->GetReal(plant->c, conn_src[pi], n_conn[pi], to_ctrl), "plant fmi2GetReal");
            check(plant->GetReal(plant->c, plant->rec, plant->n_rec, rec), "plant fmi2GetReal (recorded)");
        }
    }
    fclose(out);
    printf("GS_DONE %ld\n", n);
}

int main(void)
{
    printf("PYTHON_IN_PROCESS_AT_START %d\n", dlsym(RTLD_DEFAULT, "Py_IsInitialized") != NULL);
    char line[65536];
    while (fgets(line, sizeof line, stdin)) {
        line[strcspn(line, "\n")] = '\0';
        char cmd[32], a[4096], b[4096], c[4096];
        int slot, n_read = 0;
        if (sscanf(line, "%31s %d %n", cmd, &slot, &n_read) < 2 || slot < 0 || slot > 1) {
            if (line[0] == '\0' || line[0] == '#') continue;
            printf("BAD LINE %s\n", line);
            return 2;
        }
        const char* rest = line + n_read;
        Fmu* f = &fmus[slot];
        unsigned vr;
        if (strcmp(cmd, "load") == 0 && sscanf(rest, "%4095s %4095[^\n]", a, b) == 2) {
            char so[8300];
            snprintf(so, sizeof so, "%s/binaries/linux64/%s.so", b, a);
            if (!(f->lib = dlopen(so, RTLD_NOW | RTLD_LOCAL))) {
                printf("FAILED dlopen %s\n", dlerror());
                return 2;
            }
            SYM(f, Instantiate) SYM(f, FreeInstance) SYM(f, SetupExperiment) SYM(f, EnterInitializationMode)
            SYM(f, ExitInitializationMode) SYM(f, Terminate) SYM(f, GetReal) SYM(f, SetReal) SYM(f, SetInteger)
            SYM(f, SetBoolean) SYM(f, SetString) SYM(f, DoStep)
        } else if (strcmp(cmd, "instantiate") == 0 && sscanf(rest, "%4095s %4095s %4095s", a, b, c) == 3) {
            char flag[8] = "";
            sscanf(rest, "%*s %*s %*s %7s", flag);
            f->c = f->Instantiate(a, fmi2CoSimulation, b, c, &callbacks, fmi2False,
                                  strcmp(flag, "log") == 0 ? fmi2True : fmi2False);
            if (!f->c) {
                printf("INSTANTIATE_NULL %d\n", slot);
                return 3;
            }
            printf("INSTANTIATED %d\n", slot);
        } else if (strcmp(cmd, "setup") == 0) {
            check(f->SetupExperiment(f->c, fmi2False, 0.0, 0.0, fmi2False, 0.0), "fmi2SetupExperiment");
        } else if (strcmp(cmd, "R") == 0 && sscanf(rest, "%u %4095s", &vr, a) == 2) {
            fmi2Real v = strtod(a, NULL);
            check(f->SetReal(f->c, &vr, 1, &v), "fmi2SetReal");
        } else if (strcmp(cmd, "I") == 0 && sscanf(rest, "%u %4095s", &vr, a) == 2) {
            fmi2Integer v = (fmi2Integer)strtol(a, NULL, 10);
            check(f->SetInteger(f->c, &vr, 1, &v), "fmi2SetInteger");
        } else if (strcmp(cmd, "B") == 0 && sscanf(rest, "%u %4095s", &vr, a) == 2) {
            fmi2Boolean v = strtol(a, NULL, 10) ? fmi2True : fmi2False;
            check(f->SetBoolean(f->c, &vr, 1, &v), "fmi2SetBoolean");
        } else if (strcmp(cmd, "S") == 0 && sscanf(rest, "%u %n", &vr, &n_read) == 1) {
            fmi2String v = rest + n_read;
            check(f->SetString(f->c, &vr, 1, &v), "fmi2SetString");
        } else if (strcmp(cmd, "init") == 0) {
            check(f->EnterInitializationMode(f->c), "fmi2EnterInitializationMode");
            check(f->ExitInitializationMode(f->c), "fmi2ExitInitializationMode");
        } else if (strcmp(cmd, "conn") == 0 && sscanf(rest, "%u %4095s", &vr, a) == 2) {
            /* conn SRC SRC_VR DST_VR */
            if (n_conn[slot] == MAX_VARS) return 2;
            conn_src[slot][n_conn[slot]] = vr;
            conn_dst[slot][n_conn[slot]++] = (fmi2ValueReference)strtoul(a, NULL, 10);
        } else if (strcmp(cmd, "rec") == 0 && sscanf(rest, "%u", &vr) == 1) {
            if (f->n_rec == MAX_VARS) return 2;
            f->rec[f->n_rec++] = vr;
        } else if (strcmp(cmd, "gs") == 0 && sscanf(rest, "%d %4095s %4095s %4095[^\n]", &n_read, a, b, c) == 4) {
            /* gs CTRL PLANT H N OUT_FILE */
            if (n_read < 0 || n_read > 1 || n_read == slot) return 2;
            run_gs(f, &fmus[n_read], slot, n_read, strtod(a, NULL), strtol(b, NULL, 10), c);
        } else if (strcmp(cmd, "free") == 0) {
            check(f->Terminate(f->c), "fmi2Terminate");
            f->FreeInstance(f->c);
            f->c = NULL;
        } else {
            printf("BAD LINE %s\n", line);
            return 2;
        }
        fflush(stdout);
    }
    printf("DONE\n");
    return 0;
}
'''


@pytest.fixture(scope="module")
def c_host(tmp_path_factory) -> Path:
    """The C host, compiled with the FMI headers that ship with fmpy (as fmus/build.py does)."""
    import fmpy

    folder = tmp_path_factory.mktemp("c_host")
    (folder / "host.c").write_text(HOST_C)
    include = Path(fmpy.__file__).parent / "c-code"
    cmd = [os.environ.get("CC", "cc"), "-O1", "-Wall", f"-I{include}", str(folder / "host.c"), "-o",
           str(folder / "host"), "-ldl"]
    res = subprocess.run(cmd, capture_output=True, text=True)
    assert res.returncode == 0, f"compiling the C host failed ({' '.join(cmd)}):\n{res.stderr}"
    return folder / "host"


@pytest.fixture(scope="module")
def extracted(fmu_paths, tmp_path_factory) -> dict:
    """{'controller'|'plant': (unzip directory, model description)}."""
    out = {}
    for kind, fmu in fmu_paths.items():
        folder = tmp_path_factory.mktemp(f"c_host_{kind}")
        with zipfile.ZipFile(fmu) as z:
            z.extractall(folder)
        out[kind] = (folder, read_model_description(str(fmu)))
    return out


def clean_environment(home: Path, **extra: str) -> dict:
    """Only PATH (without this virtual environment's bin directory) and HOME, plus ``extra``:
    nothing that tells the host's dynamic loader or an embedded Python where this environment is."""
    venvs = {os.path.realpath(Path(p) / "bin") for p in (sys.prefix, os.environ.get("VIRTUAL_ENV")) if p}
    path = os.pathsep.join(p for p in os.environ.get("PATH", os.defpath).split(os.pathsep)
                           if p and os.path.realpath(p) not in venvs)
    env = {"PATH": path or os.defpath, "HOME": os.environ.get("HOME", str(home)), **extra}
    for name in ("PYTHONPATH", "PYTHONHOME", "LD_PRELOAD", "VIRTUAL_ENV", "LD_LIBRARY_PATH"):
        assert name not in env
    return env


def run_host(c_host: Path, script: list[str], env: dict) -> subprocess.CompletedProcess:
    res = subprocess.run([str(c_host)], input="\n".join(script) + "\n", capture_output=True, text=True, env=env,
                         timeout=600)
    assert res.returncode >= 0, f"the C host was killed by signal {-res.returncode}:\n{res.stdout}\n{res.stderr}"
    assert "PYTHON_IN_PROCESS_AT_START 0" in res.stdout, res.stdout  # a plain C process
    return res


def instantiate_lines(slot: int, kind: str, extracted: dict, instance: str, log: bool = False) -> list[str]:
    folder, md = extracted[kind]
    return [f"load {slot} {md.coSimulation.modelIdentifier} {folder}",
            f"instantiate {slot} {instance} {md.guid} {(folder / 'resources').as_uri()}" + (" log" if log else "")]


def set_lines(slot: int, md, values: dict) -> list[str]:
    """One fmi2Set call per variable, in the order of ``values`` (as FmuInstance.set_values)."""
    variables = {v.name: v for v in md.modelVariables}
    lines = []
    for name, value in values.items():
        v = variables[name]
        text = {"Real": lambda x: float(x).hex(), "Integer": lambda x: str(int(x)),
                "Boolean": lambda x: str(int(bool(x))), "String": str}[v.type](value)
        assert "\n" not in text, (name, text)
        lines.append(f"{v.type[0]} {slot} {v.valueReference} {text}")
    return lines


# what the C host records and the Trace row it must equal, per FMU (value order = the row's order)
def plant_records(J, K) -> list[tuple[str, list[str]]]:
    return ([("I_p_B", var_names("I_p_B", XYZ)), ("I_R_B", var_names("I_R_B", MAT3)),
             ("I_v_B", var_names("I_v_B", XYZ)), ("I_omega_B", var_names("I_omega_B", XYZ)),
             ("s", var_names("s", J)), ("ds", var_names("ds", J)), ("T", var_names("T", K)),
             ("I_p_G", var_names("I_p_G", XYZ)), ("I_v_G", var_names("I_v_G", XYZ))]
            + [("jet_p", [n for k in K for n in var_names(f"jet_p_{k}", XYZ)]),
               ("jet_l", [n for k in K for n in var_names(f"jet_l_{k}", XYZ)])])


def controller_records(J, K) -> list[tuple[str, list[str]]]:
    return [("u1", var_names("u1", K)), ("u2", var_names("u2", J)), ("V", ["V"]), ("Vdot", ["Vdot"]),
            ("sv_A_B", var_names("sv_A_B", "123456")), ("I_p_G_ref", var_names("ref_I_p_G", XYZ)),
            ("I_R_d", var_names("ref_I_R_d", MAT3))]


def test_c_host_flies_both_fmus_bit_identical_to_fmpy(urdf, fmu_paths, extracted, c_host, task1, tmp_path):
    """1 s of Task 1: the controller FMU steps 101 times, the plant FMU 100 times of 0.01 s (1000
    DART steps) in the C host; every recorded plant output and controller output (u1, u2, V,
    V̇, σ(A B̄), the reference) equals run_cosim's Trace row bit for bit."""
    params = ControllerParams()
    setup = loop_setup(urdf, task1, params, DURATION, record_links=False)
    J, K = list(setup.model.joint_names), [j.name for j in setup.model.jets]
    (_, cmd), (_, pmd) = extracted["controller"], extracted["plant"]
    cv, pv = ({v.name: v.valueReference for v in md.modelVariables} for md in (cmd, pmd))
    # the start values verification.loops.cosim's ControllerFmu and PlantFmu set
    ctrl_values = controller_parameters(setup.model, setup.params, task1, "matrix", setup.schedule is not None)
    plant_values = start_values(setup.start, setup.plant.config, J, K)
    measured = (var_names("I_p_B", XYZ) + var_names("I_R_B", MAT3) + var_names("I_v_B", XYZ)
                + var_names("I_omega_B", XYZ) + var_names("s", J) + var_names("ds", J) + var_names("T", K))
    commands = var_names("u1", K) + var_names("u2", J)
    p_rec, c_rec = plant_records(J, K), controller_records(J, K)
    out = tmp_path / "rows.bin"
    script = (instantiate_lines(0, "controller", extracted, "controller") + ["setup 0"]
              + set_lines(0, cmd, ctrl_values) + ["init 0"]
              + instantiate_lines(1, "plant", extracted, "plant") + ["setup 1"]
              + set_lines(1, pmd, plant_values) + ["init 1"]
              + [f"conn 1 {pv[n]} {cv[n]}" for n in measured] + [f"conn 0 {cv[n]} {pv[n]}" for n in commands]
              + [f"rec 1 {pv[n]}" for _, names in p_rec for n in names]
              + [f"rec 0 {cv[n]}" for _, names in c_rec for n in names]
              + [f"gs 0 1 {float(setup.params.period).hex()} {setup.n_steps} {out}", "free 0", "free 1"])
    res = run_host(c_host, script, clean_environment(tmp_path))
    assert res.returncode == 0 and "DONE" in res.stdout, \
        f"C host failed ({res.returncode}):\n{res.stdout}\n{res.stderr}"
    assert setup.n_steps == 100

    trace = run_cosim(urdf, task1, params, DURATION, controller_fmu=fmu_paths["controller"],
                      plant_fmu=fmu_paths["plant"])
    assert trace.meta["diverged"] is None and len(trace["t"]) == setup.n_steps + 1
    width = sum(len(names) for _, names in p_rec + c_rec)
    rows = np.fromfile(out, dtype=np.float64)
    assert rows.size == (setup.n_steps + 1) * width, (rows.size, width)
    rows = rows.reshape(setup.n_steps + 1, width)
    col, differ = 0, {}
    for row, names in p_rec + c_rec:
        c = np.ascontiguousarray(rows[:, col:col + len(names)])
        f = np.ascontiguousarray(np.asarray(trace[row], dtype=np.float64).reshape(len(rows), -1))
        col += len(names)
        assert c.shape == f.shape, (row, c.shape, f.shape)
        if not np.array_equal(c.view(np.uint64), f.view(np.uint64)):
            differ[row] = float(np.nanmax(np.abs(c - f)))
    assert not differ, f"C host != fmpy (max |difference| per Trace row): {differ}"
    assert np.abs(rows[-1, :3] - rows[0, :3]).max() > 1e-3  # the robot did move (Task 1 flies)


def host_log(res) -> str:
    return "\n".join(line for line in res.stdout.splitlines() if line.startswith("LOG"))


@pytest.mark.parametrize("override", [None, "environment directory"])
def test_c_host_starts_the_recorded_environment(override, extracted, c_host, tmp_path):
    """With debug logging on, fmi2Instantiate says which interpreter the FMU runs in: this
    environment (sys.prefix), recorded at build or named by JETCUB_FMU_PYTHON=<sys.prefix>."""
    extra = {ENV_PYTHON: sys.prefix} if override else {}
    res = run_host(c_host, instantiate_lines(0, "controller", extracted, "controller", log=True) + ["free 0"],
                   clean_environment(tmp_path, **extra))
    assert res.returncode == 0 and "DONE" in res.stdout, res.stdout + res.stderr
    log = host_log(res)
    version = sys.version.split()[0]
    for fragment in (f"runs in the Python environment {sys.prefix} (", f"Python {version})", "started by the FMU from",
                     f"({ENV_PYTHON})" if override else "(recorded at build)"):
        assert fragment in log, f"{fragment!r} not in: {log}"


@pytest.mark.parametrize("kind", ["controller", "plant"])
def test_missing_environment_gives_null_and_names_it(kind, extracted, c_host, tmp_path):
    gone = tmp_path / "no-such-env"
    res = run_host(c_host, instantiate_lines(0, kind, extracted, kind),
                   clean_environment(tmp_path, **{ENV_PYTHON: str(gone)}))
    assert res.returncode == FMI2_INSTANTIATE_NULL and "INSTANTIATE_NULL 0" in res.stdout, res.stdout + res.stderr
    log = host_log(res)
    model = extracted[kind][1].coSimulation.modelIdentifier
    for fragment in ("LOG [3]", f"{model}.fmu", f"{ENV_PYTHON}={gone} does not exist", "pythonfmu deploy",
                     "requirements.txt"):
        assert fragment in log, f"{fragment!r} not in: {log}"


@pytest.mark.parametrize("kind, module", [("controller", "pinocchio"), ("plant", "dartpy")])
def test_environment_without_the_packages_gives_null_and_names_them(kind, module, extracted, c_host, tmp_path):
    """A real, empty virtual environment of this Python (no pip, no packages) as the override."""
    venv = tmp_path / "empty-venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True, capture_output=True)
    res = run_host(c_host, instantiate_lines(0, kind, extracted, kind),
                   clean_environment(tmp_path, **{ENV_PYTHON: str(venv)}))
    assert res.returncode == FMI2_INSTANTIATE_NULL, res.stdout + res.stderr
    log = host_log(res)
    for fragment in ("LOG [3]", f"the Python environment {venv}", "has no module", module, "pythonfmu",
                     ENV_PYTHON, "pythonfmu deploy"):
        assert fragment in log, f"{fragment!r} not in: {log}"


def test_missing_python_library_gives_null_and_names_it(extracted, c_host, tmp_path):
    missing = tmp_path / "libpython-missing.so"
    res = run_host(c_host, instantiate_lines(0, "controller", extracted, "controller"),
                   clean_environment(tmp_path, **{ENV_LIBPYTHON: str(missing)}))
    assert res.returncode == FMI2_INSTANTIATE_NULL, res.stdout + res.stderr
    log = host_log(res)
    for fragment in ("LOG [3]", f"cannot load the Python library {ENV_LIBPYTHON}={missing}",
                     "expected the path of a shared libpython"):
        assert fragment in log, f"{fragment!r} not in: {log}"


def test_a_python_host_keeps_its_own_interpreter(fmu_paths, monkeypatch, tmp_path):
    """In fmpy's process the overrides are ignored: the FMU runs in the host's interpreter."""
    monkeypatch.setenv(ENV_PYTHON, str(tmp_path / "no-such-python"))
    monkeypatch.setenv(ENV_LIBPYTHON, str(tmp_path / "libpython-missing.so"))
    for fmu in fmu_paths.values():
        with FmuInstance(fmu, "python-host") as inst:
            inst.initialize()
            assert not [m for s, m in inst.messages if s in ("Error", "Fatal")], inst.messages


def test_the_fmu_records_the_building_interpreter(fmu_paths):
    """resources/jetcub_python.json: what the shim has compiled in (this interpreter)."""
    for fmu in fmu_paths.values():
        with zipfile.ZipFile(fmu) as z:
            record = json.loads(z.read(f"resources/{PYTHON_RECORD}"))
        assert record["python_executable"] == sys.executable and record["prefix"] == sys.prefix
        assert record["version"] == f"{sys.version_info[0]}.{sys.version_info[1]}"
        assert record["embedding"] and Path(record["libpython"]).is_file()
        assert "pythonfmu" in record["imports"] and ENV_PYTHON in record["note"]
