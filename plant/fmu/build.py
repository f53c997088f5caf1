"""Build ``PendulumCart.fmu`` (FMI 2.0, Model Exchange + Co-Simulation) from C source.

``build_fmu(out)`` compiles ``plant/fmu/src/*.c`` with the system C compiler
(``gcc -shared -fPIC ... -lm``) against the FMI 2.0 headers of the Modelica
Association's standard (fmi2Functions.h, fmi2FunctionTypes.h, fmi2TypesPlatform.h,
taken at build time from the copies that ship with fmpy, ``fmpy/c-code``; they are
not committed here) and packs the archive::

    PendulumCart.fmu
    ├── modelDescription.xml           written here, see VARIABLES
    ├── binaries/linux64/PendulumCart.so
    └── sources/
        ├── buildDescription.xml       FMI 3.0 build description (FMI 2.0.4 allows it)
        ├── pendulum_cart.h, pendulum_cart.c, fmi2_pendulum_cart.c

Single sources of truth: value references, the GUID and the C defaults come from
``src/pendulum_cart.h`` (parsed here); the parameter start values come from
:class:`model.pendulum_cart.PendulumCartParams`. The build refuses to run if
the header's defaults differ from the dataclass, so the FMU, the C code and the
Python model cannot drift apart silently. The FMU needs no Python at run time.

The binary exports the standard fmi2* names (no FMI2_FUNCTION_PREFIX); a tool that
compiles ``sources/`` into its own program defines FMI2_FUNCTION_PREFIX=PendulumCart_.
"""

from __future__ import annotations

import datetime as _dt
import os
import re
import shutil
import subprocess
import tempfile
import zipfile
from dataclasses import dataclass
from pathlib import Path
from xml.etree import ElementTree as ET

from model.pendulum_cart import PendulumCartParams

MODEL_IDENTIFIER = "PendulumCart"
SRC_DIR = Path(__file__).resolve().parent / "src"
HEADER = SRC_DIR / "pendulum_cart.h"
C_SOURCES = ("pendulum_cart.c", "fmi2_pendulum_cart.c")
SOURCE_FILES = ("pendulum_cart.h", *C_SOURCES)
DEFAULT_OUT = Path("dist") / f"{MODEL_IDENTIFIER}.fmu"
CFLAGS = ("-std=c99", "-O2", "-Wall", "-Wextra", "-fPIC", "-fvisibility=hidden")


def fmi2_include_dir() -> Path:
    """Directory with the standard FMI 2.0 headers (fmpy's copies)."""
    import fmpy

    path = Path(fmpy.__file__).resolve().parent / "c-code"
    if not (path / "fmi2Functions.h").is_file():
        raise FileNotFoundError(f"FMI 2.0 headers not found in {path}")
    return path


@dataclass(frozen=True)
class HeaderInfo:
    guid: str
    vr: dict[str, int]  # macro suffix (e.g. "THETA_DOT") -> value reference
    defaults: dict[str, float]  # macro suffix (e.g. "L") -> default value


def parse_header(path: Path = HEADER) -> HeaderInfo:
    text = path.read_text()
    guid = re.search(r'#define\s+PC_GUID\s+"([^"]+)"', text)
    if guid is None:
        raise ValueError(f"no PC_GUID in {path}")
    vr = {m[1]: int(m[2]) for m in re.finditer(r"#define\s+PC_VR_(\w+)\s+(\d+)", text)}
    defaults = {m[1]: float(m[2]) for m in re.finditer(r"#define\s+PC_DEFAULT_(\w+)\s+([-+0-9.eE]+)", text)}
    return HeaderInfo(guid=guid[1], vr=vr, defaults=defaults)


# ----------------------------------------------------------------- variables

@dataclass(frozen=True)
class Var:
    name: str
    macro: str  # PC_VR_<macro> in pendulum_cart.h
    causality: str
    variability: str
    initial: str | None
    unit: str
    description: str
    start: float | None = None
    derivative_of: str | None = None  # name of the state this is the derivative of
    display_unit: str | None = None


_P = PendulumCartParams()
#: python field name -> header macro suffix of its default and value reference
PARAM_MACROS = {"l": "L", "m": "M_PEND", "M": "M_CART", "g": "G", "d": "D"}

VARIABLES: tuple[Var, ...] = (
    Var("x", "X", "output", "continuous", "exact", "m", "cart (support point) position", 0.0),
    Var("v", "V", "output", "continuous", "exact", "m/s", "cart velocity", 0.0),
    Var("theta", "THETA", "output", "continuous", "exact", "rad",
        "pendulum angle from vertical, positive = leaning forward (+x)", 0.0, display_unit="deg"),
    Var("theta_dot", "THETA_DOT", "output", "continuous", "exact", "rad/s", "pendulum angular rate", 0.0,
        display_unit="deg/s"),
    Var("der(x)", "DER_X", "local", "continuous", "calculated", "m/s", "time derivative of x", derivative_of="x"),
    Var("der(v)", "DER_V", "local", "continuous", "calculated", "m/s2", "time derivative of v (= a)",
        derivative_of="v"),
    Var("der(theta)", "DER_THETA", "local", "continuous", "calculated", "rad/s", "time derivative of theta",
        derivative_of="theta"),
    Var("der(theta_dot)", "DER_THETA_DOT", "local", "continuous", "calculated", "rad/s2",
        "(g sin(theta) - a cos(theta))/l - d/(m l^2) theta_dot", derivative_of="theta_dot"),
    Var("a", "A", "input", "continuous", None, "m/s2", "cart acceleration (input)", 0.0),
    Var("F", "F", "output", "continuous", "calculated", "N",
        "horizontal force on the cart realising a: (M+m) a + m l (cos(theta) theta'' - sin(theta) theta_dot^2)"),
    Var("x_mass", "X_MASS", "output", "continuous", "calculated", "m",
        "horizontal position of the pendulum mass, x + l sin(theta)"),
    Var("xi", "XI", "output", "continuous", "calculated", "m",
        "capture point ahead of the pivot, l tan(theta) + l theta_dot/(omega cos^2(theta)) = step correction dS"),
    Var("l", "L", "parameter", "fixed", "exact", "m", "pendulum length (CoM height of the robot)", _P.l),
    Var("m", "M_PEND", "parameter", "fixed", "exact", "kg", "pendulum (trunk) mass", _P.m),
    Var("M", "M_CART", "parameter", "fixed", "exact", "kg", "cart (legs) mass", _P.M),
    Var("g", "G", "parameter", "fixed", "exact", "m/s2", "gravitational acceleration", _P.g),
    Var("d", "D", "parameter", "fixed", "exact", "N.m.s/rad", "hinge damping (zeta = d/(m l^2) in 1/s)", _P.d),
    Var("omega", "OMEGA", "calculatedParameter", "fixed", "calculated", "1/s", "sqrt(g/l)"),
    Var("cs_step", "CS_STEP", "parameter", "fixed", "exact", "s",
        "Co-Simulation only: maximum internal RK4 step", None),
)

#: unit name -> (BaseUnit exponents, display units {name: factor})
UNITS: dict[str, tuple[dict[str, int], dict[str, float]]] = {
    "m": ({"m": 1}, {}),
    "m/s": ({"m": 1, "s": -1}, {}),
    "m/s2": ({"m": 1, "s": -2}, {}),
    "rad": ({"rad": 1}, {"deg": 57.29577951308232}),
    "rad/s": ({"rad": 1, "s": -1}, {"deg/s": 57.29577951308232}),
    "rad/s2": ({"rad": 1, "s": -2}, {}),
    "N": ({"kg": 1, "m": 1, "s": -2}, {}),
    "kg": ({"kg": 1}, {}),
    "s": ({"s": 1}, {}),
    "1/s": ({"s": -1}, {}),
    "N.m.s/rad": ({"kg": 1, "m": 2, "s": -1, "rad": -1}, {}),
}

#: dependencies (by variable name); see the FMI 2.0 standard, section 2.2.8
OUTPUT_DEPS = {
    "x": ["x"], "v": ["v"], "theta": ["theta"], "theta_dot": ["theta_dot"],
    "F": ["theta", "theta_dot", "a"], "x_mass": ["x", "theta"], "xi": ["theta", "theta_dot"],
}
DERIVATIVE_DEPS = {
    "der(x)": ["v"], "der(v)": ["a"], "der(theta)": ["theta_dot"],
    "der(theta_dot)": ["theta", "theta_dot", "a"],
}
#: in Initialization Mode the knowns are the input, the exact start values and the parameters
INITIAL_DEPS = {
    "der(x)": ["v"], "der(v)": ["a"], "der(theta)": ["theta_dot"],
    "der(theta_dot)": ["theta", "theta_dot", "a", "l", "m", "g", "d"],
    "F": ["theta", "theta_dot", "a", "l", "m", "M", "g", "d"],
    "x_mass": ["x", "theta", "l"],
    "xi": ["theta", "theta_dot", "l", "g"],
    "omega": ["l", "g"],
}


def _check_consistency(info: HeaderInfo) -> None:
    names = [v.macro for v in VARIABLES]
    missing = sorted(set(info.vr) - set(names))
    if missing:
        raise ValueError(f"value references in {HEADER.name} without a variable: {missing}")
    for var in VARIABLES:
        if var.macro not in info.vr:
            raise ValueError(f"variable {var.name!r}: no PC_VR_{var.macro} in {HEADER.name}")
    if len({info.vr[v.macro] for v in VARIABLES}) != len(VARIABLES):
        raise ValueError("value references are not unique")
    for field, macro in PARAM_MACROS.items():
        c_default, py_default = info.defaults.get(macro), getattr(_P, field)
        if c_default != py_default:
            raise ValueError(f"default of {field!r} differs: C {c_default} vs Python {py_default}")
    dep_names = {v.name for v in VARIABLES}
    for table in (OUTPUT_DEPS, DERIVATIVE_DEPS, INITIAL_DEPS):
        for key, deps in table.items():
            if key not in dep_names or not set(deps) <= dep_names:
                raise ValueError(f"bad dependency entry {key}: {deps}")


def _fmt(value: float) -> str:
    return repr(float(value))


def model_description_xml(info: HeaderInfo | None = None, timestamp: str | None = None) -> str:
    """The complete modelDescription.xml (FMI 2.0) as a string."""
    info = info or parse_header()
    _check_consistency(info)
    if timestamp is None:
        epoch = os.environ.get("SOURCE_DATE_EPOCH")
        when = _dt.datetime.fromtimestamp(int(epoch), _dt.timezone.utc) if epoch else _dt.datetime.now(_dt.timezone.utc)
        timestamp = when.replace(microsecond=0).strftime("%Y-%m-%dT%H:%M:%SZ")

    root = ET.Element("fmiModelDescription", {
        "fmiVersion": "2.0",
        "modelName": MODEL_IDENTIFIER,
        "guid": info.guid,
        "description": "Inverted pendulum (trunk) on a cart (legs) driven by the cart acceleration: "
                       "l theta'' = g sin(theta) - a cos(theta) - d/(m l) theta'. Reference model of the "
                       "biped learning gradient (Missura & Behnke, Online Learning of Bipedal Walking Stabilization).",
        "author": "biped project",
        "version": "1.0",
        "copyright": "biped project",
        "license": "MIT",
        "generationTool": "biped plant/fmu/build.py",
        "generationDateAndTime": timestamp,
        "variableNamingConvention": "structured",
        "numberOfEventIndicators": "0",
    })
    common = {
        "modelIdentifier": MODEL_IDENTIFIER,
        "needsExecutionTool": "false",
        "canBeInstantiatedOnlyOncePerProcess": "false",
        "canNotUseMemoryManagementFunctions": "false",
        "canGetAndSetFMUstate": "true",
        "canSerializeFMUstate": "true",
        "providesDirectionalDerivative": "true",
    }
    me = ET.SubElement(root, "ModelExchange", {**common, "completedIntegratorStepNotNeeded": "true"})
    cs = ET.SubElement(root, "CoSimulation", {
        **common,
        "canHandleVariableCommunicationStepSize": "true",
        "canInterpolateInputs": "true",
        "maxOutputDerivativeOrder": "1",
        "canRunAsynchronuously": "false",
    })
    for parent in (me, cs):
        files = ET.SubElement(parent, "SourceFiles")
        for name in C_SOURCES:
            ET.SubElement(files, "File", {"name": name})

    units = ET.SubElement(root, "UnitDefinitions")
    for name, (base, displays) in UNITS.items():
        unit = ET.SubElement(units, "Unit", {"name": name})
        ET.SubElement(unit, "BaseUnit", {k: str(e) for k, e in base.items()})
        for dname, factor in displays.items():
            ET.SubElement(unit, "DisplayUnit", {"name": dname, "factor": _fmt(factor)})

    cats = ET.SubElement(root, "LogCategories")
    ET.SubElement(cats, "Category", {"name": "logStatusError", "description": "errors (on by default)"})
    ET.SubElement(cats, "Category", {"name": "logCalls", "description": "every FMI function call"})

    ET.SubElement(root, "DefaultExperiment", {
        "startTime": "0.0", "stopTime": "1.0", "tolerance": "1e-08", "stepSize": "0.001"})

    index = {v.name: i + 1 for i, v in enumerate(VARIABLES)}
    mvars = ET.SubElement(root, "ModelVariables")
    for var in VARIABLES:
        attrs = {
            "name": var.name,
            "valueReference": str(info.vr[var.macro]),
            "description": var.description,
            "causality": var.causality,
            "variability": var.variability,
        }
        if var.initial is not None:
            attrs["initial"] = var.initial
        sv = ET.SubElement(mvars, "ScalarVariable", attrs)
        real = {"unit": var.unit}
        if var.display_unit:
            real["displayUnit"] = var.display_unit
        start = var.start
        if var.macro == "CS_STEP":
            start = info.defaults["CS_STEP"]
        if start is not None:
            real["start"] = _fmt(start)
        if var.derivative_of:
            real["derivative"] = str(index[var.derivative_of])
        ET.SubElement(sv, "Real", real)

    def unknowns(parent: ET.Element, table: dict[str, list[str]]) -> None:
        for name in sorted(table, key=index.__getitem__):
            deps = " ".join(str(i) for i in sorted(index[d] for d in table[name]))
            ET.SubElement(parent, "Unknown", {"index": str(index[name]), "dependencies": deps})

    structure = ET.SubElement(root, "ModelStructure")
    unknowns(ET.SubElement(structure, "Outputs"), OUTPUT_DEPS)
    unknowns(ET.SubElement(structure, "Derivatives"), DERIVATIVE_DEPS)
    unknowns(ET.SubElement(structure, "InitialUnknowns"), INITIAL_DEPS)

    ET.indent(root, space="  ")
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


def build_description_xml() -> str:
    """sources/buildDescription.xml in the FMI 3.0 format."""
    root = ET.Element("fmiBuildDescription", {"fmiVersion": "3.0"})
    config = ET.SubElement(root, "BuildConfiguration", {"modelIdentifier": MODEL_IDENTIFIER})
    files = ET.SubElement(config, "SourceFileSet", {"language": "C99"})
    for name in C_SOURCES:
        ET.SubElement(files, "SourceFile", {"name": name})
    ET.SubElement(config, "Library", {"name": "m"})
    ET.indent(root, space="  ")
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


# --------------------------------------------------------------------- build

def compile_shared(sources: list[Path], out: Path, cc: str | None = None, defines: tuple[str, ...] = ()) -> Path:
    """Compile C ``sources`` into the shared object ``out`` (raises on compiler errors)."""
    cc = cc or os.environ.get("CC") or "gcc"
    if shutil.which(cc) is None:
        raise FileNotFoundError(f"C compiler {cc!r} not found")
    include = {str(Path(s).resolve().parent) for s in sources}
    cmd = [cc, *CFLAGS, "-shared", *(f"-I{d}" for d in sorted(include)), f"-I{fmi2_include_dir()}",
           *(f"-D{d}" for d in defines), "-o", str(out), *map(str, sources), "-lm"]
    out.parent.mkdir(parents=True, exist_ok=True)
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"compilation failed ({' '.join(cmd)}):\n{proc.stderr}")
    return out


def build_fmu(out: str | os.PathLike = DEFAULT_OUT, cc: str | None = None) -> Path:
    """Compile and pack the FMU into ``out`` (relative paths: to the working directory)."""
    out = Path(out)
    info = parse_header()
    xml = model_description_xml(info)
    with tempfile.TemporaryDirectory(prefix="pcfmu-") as tmp:
        so = Path(tmp) / f"{MODEL_IDENTIFIER}.so"
        compile_shared([SRC_DIR / name for name in C_SOURCES], so, cc)
        out.parent.mkdir(parents=True, exist_ok=True)
        partial = out.with_name(out.name + ".part")
        with zipfile.ZipFile(partial, "w", compression=zipfile.ZIP_DEFLATED) as zf:
            zf.writestr("modelDescription.xml", xml)
            zf.write(so, f"binaries/linux64/{MODEL_IDENTIFIER}.so")
            zf.writestr("sources/buildDescription.xml", build_description_xml())
            for name in SOURCE_FILES:
                zf.write(SRC_DIR / name, f"sources/{name}")
        partial.replace(out)
    return out


def inputs_of_build() -> list[Path]:
    """Files whose change makes a built FMU stale."""
    from model import pendulum_cart

    return [*(SRC_DIR / n for n in SOURCE_FILES), Path(__file__).resolve(), Path(pendulum_cart.__file__).resolve()]


def is_up_to_date(out: str | os.PathLike) -> bool:
    out = Path(out)
    if not out.is_file():
        return False
    built = out.stat().st_mtime
    return all(p.stat().st_mtime <= built for p in inputs_of_build())


def ensure_built(out: str | os.PathLike = DEFAULT_OUT) -> tuple[Path, bool]:
    """Build ``out`` unless it is newer than all its inputs; returns (path, rebuilt)."""
    if is_up_to_date(out):
        return Path(out), False
    return build_fmu(out), True


__all__ = [
    "DEFAULT_OUT", "MODEL_IDENTIFIER", "VARIABLES", "build_fmu", "ensure_built", "is_up_to_date", "model_description_xml",
    "build_description_xml", "parse_header", "compile_shared", "fmi2_include_dir",
]
