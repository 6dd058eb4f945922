"""Instructions per controller tick, counted by callgrind (deterministic, load-independent).

A small C driver (written to a temporary directory) links the controller sources of
``actuator_rt/csrc`` with the project's release flags (``-O3 -ffp-contract=off``), loads each
lathe controller's download block (designs from :mod:`actuator_rt.design`), runs warm-up ticks
and then 20,000 ticks of ``rt_ctrl_step`` on a 2-lobe profile; ``valgrind --tool=callgrind
--toggle-collect=rt_ctrl_step`` counts only the instructions inside the controller tick
(callees included, the plant and the driver excluded).  Every controller is counted (stderr) and
the heaviest is printed as one line: ``instructions_per_tick=...`` (bar <= 2,000, goal <= 1,000).

A second driver runs the full tick (``pt_rt_tick``: phase tracker, schedule player with its
ZPETC preview, supervisor, controller, voltage clamp; ``csrc/rt_tick.h``), compiled with
link-time optimisation as the package builds it (``-flto``), on a 1,280 rpm
encoder (4,096 lines x 4) and a schedule that ramps an offset and plays a 2-lobe profile,
closed around the C plant simulator (whose instructions are not counted); the heaviest
controller's count is the second line:
``full_tick_instructions_per_tick=...``.  The same driver with that controller then plays an
M156 profile table instead of the M154 (a 1-degree rounded hexagon growing between two Z
stations: 180 harmonics, the Z between them, so every coefficient is a Hermite blend): third
line ``full_tick_table_instructions_per_tick=...`` with its ratio to the M154 tick.

Run: ``python bench/bench_tick_instructions.py`` (needs gcc and valgrind).
"""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from actuator_rt import rt
from actuator_rt.actuator_config import ActuatorConfig
from actuator_rt.design.pid import design_pid
from actuator_rt.design.reference_model import ReferenceModel
from actuator_rt.design.rst import design_rst
from actuator_rt.design.state_feedback import design_state_feedback
from actuator_rt.design.zpetc import design_zpetc
from actuator_rt.nonlinear_plant import NonlinearPlant
from actuator_rt.plant import DiscretePlant
from spindle_sync.config import load_config

CSRC = Path(__file__).resolve().parents[1] / "actuator_rt" / "csrc"
SOURCES = ["rt_common.c", "pid.c", "rst.c", "zpetc.c", "ssf.c", "repetitive.c", "rt_ctrl.c"]
TICK_SOURCES = SOURCES + ["tracker.c", "player.c", "supervisor.c", "rt_tick.c", "plant.c", "prng.c"]
TICKS = 20_000

DRIVER = r"""
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include "rt_ctrl.h"

static double fb[4096], zp[256], rep[16];
static double r_in[%(ticks)d], y_in[%(ticks)d];

static size_t read_block(FILE *f, double *dst, size_t cap)
{
    double n;
    if (fread(&n, sizeof n, 1, f) != 1 || n < 0 || (size_t)n > cap) exit(2);
    if (n > 0 && fread(dst, sizeof(double), (size_t)n, f) != (size_t)n) exit(2);
    return (size_t)n;
}

int main(int argc, char **argv)
{
    static rt_ctrl c;
    rt_ctrl_out out;
    double kind, acc = 0.0;
    size_t nfb, nzp, nrep;
    int k;
    const double w = 1280.0 / 60.0 * 0.0002;
    FILE *f = argc > 1 ? fopen(argv[1], "rb") : NULL;
    if (!f || fread(&kind, sizeof kind, 1, f) != 1) return 2;
    nfb = read_block(f, fb, 4096);
    nzp = read_block(f, zp, 256);
    nrep = read_block(f, rep, 16);
    fclose(f);
    rt_ctrl_init(&c, -500.0, 500.0);
    if (rt_ctrl_load_feedback(&c, (int)kind, fb, nfb) != RT_OK) return 3;
    if (nzp && rt_ctrl_load_zpetc(&c, zp, nzp) != RT_OK) return 3;
    if (nrep && rt_ctrl_load_repetitive(&c, rep, nrep) != RT_OK) return 3;
    for (k = 0; k < %(ticks)d; ++k) {
        double ph = fmod(k * w, 1.0);
        r_in[k] = 10.0 * cos(2.0 * 3.141592653589793 * 2.0 * ph);
        y_in[k] = 0.95 * r_in[k] + 0.01 * sin(0.37 * k);
    }
    for (k = 0; k < %(ticks)d; ++k) {   /* counted: the tick only */
        rt_ctrl_step(&c, r_in[k], r_in[(k + 6) %% %(ticks)d], y_in[k], fmod(k * w, 1.0), w, 1, &out);
        acc += out.u;
    }
    printf("%%g\n", acc);
    return 0;
}
"""


TICK_DRIVER = r"""
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include "plant.h"
#include "rt_tick.h"

static double cfg[64], fb[4096], zp[256], rep[16], plant_w[64];
static rt_plant plant;
static unsigned char sched[40000];
static pt_tick_in in_k[%(ticks)d];
static pt_rt rt;

static size_t read_block(FILE *f, double *dst, size_t cap)
{
    double n;
    if (fread(&n, sizeof n, 1, f) != 1 || n < 0 || (size_t)n > cap) exit(2);
    if (n > 0 && fread(dst, sizeof(double), (size_t)n, f) != (size_t)n) exit(2);
    return (size_t)n;
}

/* The counted function: with link-time optimisation (as the package builds the core) the tick
 * is inlined into its caller, so the count needs a caller of its own. */
static __attribute__((noinline)) void tick_once(const pt_tick_in *in, pt_tick_out *out)
{
    pt_rt_tick(&rt, in, out);
}

int main(int argc, char **argv)
{
    pt_tick_out out;
    double kind, nsched, acc = 0.0;
    size_t ncfg, nfb, nzp, nrep, nplant;
    int k;
    const double cpr = 16384.0, rps = 1280.0 / 60.0, dt = 0.0002;
    unsigned serial = 0;
    long long cell_prev = -1;
    FILE *f = argc > 1 ? fopen(argv[1], "rb") : NULL;
    if (!f || fread(&kind, sizeof kind, 1, f) != 1) return 2;
    ncfg = read_block(f, cfg, 64);
    nfb = read_block(f, fb, 4096);
    nzp = read_block(f, zp, 256);
    nrep = read_block(f, rep, 16);
    nplant = read_block(f, plant_w, 64);
    if (fread(&nsched, sizeof nsched, 1, f) != 1 || nsched > 40000) return 2;
    if (fread(sched, 1, (size_t)nsched, f) != (size_t)nsched) return 2;
    fclose(f);
    if (rt_plant_load(&plant, plant_w, nplant, 1u) != RT_OK) return 3;
    if (pt_rt_configure(&rt, cfg, ncfg) != RT_OK) return 3;
    if (pt_rt_load_feedback(&rt, (int)kind, fb, nfb) != RT_OK) return 3;
    if (nzp && pt_rt_load_zpetc(&rt, zp, nzp) != RT_OK) return 3;
    if (nrep && pt_rt_load_repetitive(&rt, rep, nrep) != RT_OK) return 3;
    if (pt_rt_load_schedule(&rt, sched, (size_t)nsched) != 0) return 4;
    for (k = 0; k < %(ticks)d; ++k) {   /* the encoder interface of a spindle at 1280 rpm */
        long long cell = (long long)floor((0.3 + k * rps * dt) * cpr);
        if (cell_prev >= 0 && cell / (long long)cpr != cell_prev / (long long)cpr) {
            serial += 1u;
        }
        cell_prev = cell;
        in_k[k].encoder_count = (uint32_t)cell;
        in_k[k].index_latch = (uint32_t)((cell / (long long)cpr) * (long long)cpr);
        in_k[k].index_serial = serial;
        in_k[k].sensor_in_range = 1;
        in_k[k].cnc_sync_index = 2u;
        in_k[k].estop = 0;
        in_k[k].ticks_since_host_msg = 0u;
        in_k[k].deadline_overrun = 0;
    }
    for (k = 0; k < %(ticks)d; ++k) {
        in_k[k].sensor_um = plant.out.sensor_um;
        in_k[k].sensor_in_range = plant.out.in_range;
        tick_once(&in_k[k], &out);            /* counted: the tick and its callees */
        rt_plant_step(&plant, out.amp_cmd_v, 0.0);
        acc += out.amp_cmd_v;
    }
    if (out.fault != 0) return 5;
    printf("%%g\n", acc);
    return 0;
}
"""


def tick_config_block() -> np.ndarray:
    """The lathe loop's configuration block (4,096-line encoder)."""
    from actuator_rt.loop_config import SupervisorConfig
    from actuator_rt.loop_config import TrackerConfig
    lathe = load_config("actuators", "lathe", ActuatorConfig)
    p = DiscretePlant.from_config(lathe.plant)
    return rt.loop_config_block(TrackerConfig(counts_per_rev=16384, dt_s=p.dt_s),
                                SupervisorConfig.from_actuator(lathe), u_min_v=-500.0,
                                u_max_v=500.0, latency_lead_s=(p.delay_steps + 1) * p.dt_s,
                                open_loop_gain_um_per_v=p.dc_gain_um_per_v)


def tick_schedule() -> bytes:
    """Offset ramp, then a 2-lobe 16 um p-p profile, packed."""
    from actuator_rt.schedule import Offset, PhaseSchedule, ProfileOn
    return PhaseSchedule((Offset(target_um=4.0, ramp_revs=2.0, sync_index=1),
                          ProfileOn(amplitude_pp_um=16.0, lobes=2, ramp_revs=1.0,
                                    sync_index=2))).to_bytes()


def table_schedule() -> bytes:
    """Offset ramp, then an M156 table: a 1-degree rounded hexagon (180 harmonics) whose depth
    grows between two Z stations (the tick runs at Z = 0, between them), packed."""
    from actuator_rt.profile_series import series_from_table
    from actuator_rt.schedule import Offset, PhaseSchedule, TableOn
    theta = np.arange(360) / 360.0
    local = (theta * 6.0) % 1.0 - 0.5
    hexagon = 6.0 * (1.0 - np.minimum(np.cos(np.pi / 6) / np.cos(2 * np.pi * local / 6.0), 0.97))
    series = series_from_table([-10.0, 25.0], [hexagon, 1.5 * hexagon])
    return PhaseSchedule((Offset(target_um=-4.0, ramp_revs=2.0, sync_index=1),
                          TableOn(series=series, ramp_revs=1.0, sync_index=2))).to_bytes()


def lathe_blocks() -> dict:
    """Download blocks of every lathe controller variant."""
    lathe = load_config("actuators", "lathe", ActuatorConfig)
    p = DiscretePlant.from_config(lathe.plant)
    model = ReferenceModel.design(300.0, 0.8, p.dt_s)
    rst = rt.rst_block_from_design(design_rst(p, model.am_q, model.am_q, integrator=True))
    num, d = model.with_plant_zero(p)
    zp = rt.zpetc_block_from_design(design_zpetc([0.0] * (d + 1) + list(num), model.am_q,
                                                 dt_s=p.dt_s))
    ssf = rt.ssf_block_from_design(design_state_feedback(
        p, reference_freq_hz=300.0, reference_zeta=0.8, feedback_freq_hz=500.0,
        feedback_zeta=0.8, observer_freq_hz=2500.0, observer_zeta=0.5,
        disturbance_freq_hz=350.0, disturbance_zeta=0.7))
    pid = rt.pid_block_from_design(design_pid(p, bandwidth_hz=150.0, phase_margin_deg=45.0,
                                              u_min=-500.0, u_max=500.0))
    rep = rt.RepetitiveFeedforward(256, 0.3, 0.1, 0.0, 9.0, 10.0).to_block()
    none = np.zeros(0)
    return {
        "pid": (rt.KIND_PID, pid, none, none),
        "rst": (rt.KIND_RST, rst, none, none),
        "rst+zpetc": (rt.KIND_RST, rst, zp, none),
        "ssf": (rt.KIND_SSF, ssf, none, none),
        "rst+zpetc+repetitive": (rt.KIND_RST, rst, zp, rep),
        "ssf+repetitive": (rt.KIND_SSF, ssf, none, rep),
    }


def count(exe: Path, data: Path, out: Path, function: str = "rt_ctrl_step") -> int:
    """Instructions callgrind attributes to ``function`` and its callees."""
    subprocess.run(["valgrind", "--tool=callgrind", f"--toggle-collect={function}",
                    f"--callgrind-out-file={out}", str(exe), str(data)],
                   check=True, capture_output=True)
    m = re.search(r"^(?:summary|totals):\s*(\d+)", out.read_text(), re.MULTILINE)
    if m is None:
        raise RuntimeError("no totals in the callgrind output")
    return int(m.group(1))


def main() -> int:
    for tool in ("gcc", "valgrind"):
        if shutil.which(tool) is None:
            print(f"{tool} not found", file=sys.stderr)
            return 1
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        (tmp / "driver.c").write_text(DRIVER % {"ticks": TICKS})
        exe = tmp / "driver"
        subprocess.run(["gcc", "-std=c99", "-O3", "-ffp-contract=off", "-fno-math-errno",
                        "-I", str(CSRC), "-o", str(exe), str(tmp / "driver.c"),
                        *(str(CSRC / s) for s in SOURCES), "-lm"], check=True)
        results = {}
        for name, (kind, fb, zp, rep) in lathe_blocks().items():
            data = tmp / f"{name}.bin"
            with open(data, "wb") as f:
                np.array([kind], dtype=np.float64).tofile(f)
                for blk in (fb, zp, rep):
                    np.concatenate([[len(blk)], blk]).astype(np.float64).tofile(f)
            results[name] = count(exe, data, tmp / f"{name}.cg") / TICKS
            print(f"{name}: {results[name]:.0f} instructions/tick", file=sys.stderr)
        (tmp / "tick_driver.c").write_text(TICK_DRIVER % {"ticks": TICKS})
        tick_exe = tmp / "tick_driver"
        subprocess.run(["gcc", "-std=c99", "-O3", "-flto", "-ffp-contract=off", "-fno-math-errno",
                        "-I", str(CSRC), "-o", str(tick_exe), str(tmp / "tick_driver.c"),
                        *(str(CSRC / s) for s in TICK_SOURCES), "-lm"], check=True)
        cfg, sched = tick_config_block(), tick_schedule()
        plant = rt.plant_block(NonlinearPlant(load_config("actuators", "lathe", ActuatorConfig),
                                              seed=1))
        full = {}
        blocks = lathe_blocks()

        def tick_count(name: str, schedule: bytes, tag: str) -> float:
            kind, fb, zp, rep = blocks[name]
            data = tmp / f"tick-{tag}{name}.bin"
            with open(data, "wb") as f:
                np.array([kind], dtype=np.float64).tofile(f)
                for blk in (cfg, fb, zp, rep, plant):
                    np.concatenate([[len(blk)], blk]).astype(np.float64).tofile(f)
                np.array([len(schedule)], dtype=np.float64).tofile(f)
                f.write(schedule)
            return count(tick_exe, data, tmp / f"tick-{tag}{name}.cg", "tick_once") / TICKS

        for name in blocks:
            full[name] = tick_count(name, sched, "")
            print(f"full tick, {name}: {full[name]:.0f} instructions/tick", file=sys.stderr)
        heaviest_full = max(full, key=full.get)
        table = tick_count(heaviest_full, table_schedule(), "table-")
    heaviest = max(results, key=results.get)
    print(f"instructions_per_tick={results[heaviest]:.0f}")
    print(f"full_tick_instructions_per_tick={full[heaviest_full]:.0f} ({heaviest_full})")
    print(f"full_tick_table_instructions_per_tick={table:.0f} ({heaviest_full}, M156 180 harmonics "
          f"at 2 Z stations; {table / full[heaviest_full]:.2f} x the M154 tick)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
