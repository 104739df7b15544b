"""Where the real autopilot SITL binaries are, from the environment (the real-autopilot tier).

`APF_ARDUCOPTER_SITL` names an ArduCopter SITL binary (`arducopter`, built with
`./waf configure --board sitl && ./waf copter`); its `copter.parm` defaults file is looked for
beside it unless `APF_ARDUCOPTER_PARM` names one. `APF_PX4_SITL` names a PX4 SITL folder holding
`bin/px4` and `etc/` (`make px4_sitl_default`, SIH model). Absent, the tests skip and say how to
get them; with `APF_REQUIRE_SITL_REAL=1` (what `.ci/run` sets when `../shared/peers` is there) a
missing binary, or any skip of this tier, fails the run instead.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import pytest

from tests.helpers import CONVENTIONAL_PORTS, free_udp_port

HOW_TO_GET = (
    "see the README, section 'Real autopilots': build ArduCopter SITL "
    "(./waf configure --board sitl && ./waf copter) or PX4 SITL (make px4_sitl_default) from "
    "source, then set {var}"
)


def required() -> bool:
    """True when this tier must run (CI with the peers present): a skip is then a failure."""
    return os.environ.get("APF_REQUIRE_SITL_REAL", "") not in ("", "0")


def _missing(var: str, why: str) -> None:
    message = f"{var} {why}: {HOW_TO_GET.format(var=var)}"
    if required():
        pytest.fail(f"APF_REQUIRE_SITL_REAL is set but {message}", pytrace=False)
    pytest.skip(message)


@dataclass(frozen=True)
class ArduCopterSitl:
    binary: Path  # the arducopter SITL executable
    defaults: Path  # copter.parm (Tools/autotest/default_params/copter.parm)


@dataclass(frozen=True)
class Px4Sitl:
    root: Path  # holds bin/px4 and etc/

    @property
    def binary(self) -> Path:
        return self.root / "bin" / "px4"

    @property
    def etc(self) -> Path:
        return self.root / "etc"


def arducopter() -> ArduCopterSitl:
    """The ArduCopter SITL named by APF_ARDUCOPTER_SITL, or skip (fail when required)."""
    var = "APF_ARDUCOPTER_SITL"
    value = os.environ.get(var)
    if not value:
        _missing(var, "is not set")
    binary = Path(str(value)).expanduser().resolve()
    if not (binary.is_file() and os.access(binary, os.X_OK)):
        _missing(var, f"does not name an executable ({binary})")
    parm = os.environ.get("APF_ARDUCOPTER_PARM")
    defaults = Path(parm).expanduser().resolve() if parm else binary.parent / "copter.parm"
    if not defaults.is_file():
        _missing(var, f"has no copter.parm beside it ({defaults}; or set APF_ARDUCOPTER_PARM)")
    return ArduCopterSitl(binary=binary, defaults=defaults)


def px4() -> Px4Sitl:
    """The PX4 SITL folder named by APF_PX4_SITL, or skip (fail when required)."""
    var = "APF_PX4_SITL"
    value = os.environ.get(var)
    if not value:
        _missing(var, "is not set")
    sitl = Px4Sitl(root=Path(str(value)).expanduser().resolve())
    if not (sitl.binary.is_file() and os.access(sitl.binary, os.X_OK)):
        _missing(var, f"has no executable bin/px4 ({sitl.binary})")
    if not sitl.etc.is_dir():
        _missing(var, f"has no etc/ folder ({sitl.etc})")
    return sitl


# --- starting them -------------------------------------------------------------------------------


def _free(port: int, kind: int) -> bool:
    """Whether ``port`` (TCP or UDP, by ``kind``) can be bound on 127.0.0.1 now."""
    with socket.socket(socket.AF_INET, kind) as sock:
        try:
            sock.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def _instance(ports: Callable[[int], tuple[list[int], list[int]]]) -> int:
    """A SITL instance >= 1 whose (TCP, UDP) ports are free and none conventional."""
    for n in range(1, 60):
        tcp, udp = ports(n)
        if CONVENTIONAL_PORTS & {*tcp, *udp}:
            continue
        if all(_free(p, socket.SOCK_STREAM) for p in tcp) and all(
            _free(p, socket.SOCK_DGRAM) for p in udp
        ):
            return n
    raise RuntimeError("no SITL instance between 1 and 59 has its ports free")


@dataclass
class RunningSitl:
    """A started real SITL: the companion's MAVLink URL, the observer's, and the process."""

    process: subprocess.Popen[bytes]
    workdir: Path
    instance: int
    companion_url: str  # what the daemon's vehicle.mavlink_url should be
    observer_url: str  # a second link, for an Observer
    system_id: int
    log_path: Path

    def alive(self) -> bool:
        return self.process.poll() is None

    def stop(self) -> None:
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGTERM)
            try:
                self.process.wait(10.0)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait(5.0)

    def output(self) -> str:
        return self.log_path.read_text(encoding="utf-8", errors="replace")


def _arducopter_ports(n: int) -> tuple[list[int], list[int]]:
    # libraries/AP_HAL_SITL/SITL_cmdline.cpp: base_port 5760 + 10 N (SERIAL0-2 on +0, +2, +3),
    # rc_in_port 5501 + 10 N, and the simulator's FDM ports 9002/9003 + 10 N (UDP).
    tcp = [5760 + 10 * n, 5762 + 10 * n, 5763 + 10 * n]
    udp = [5501 + 10 * n, 9002 + 10 * n, 9003 + 10 * n]
    return tcp, udp


def start_arducopter(
    sitl: ArduCopterSitl,
    workdir: Path,
    speedup: float = 1.0,
    extra_params: dict[str, float] | None = None,
    home: str | None = None,
) -> RunningSitl:
    """ArduCopter SITL (quad) with SERIAL0 sending to a free UDP port the daemon listens on
    (`udpin`), and SERIAL1 (TCP 5762 + 10 N) as the observer's link. `extra_params` go into a
    second defaults file after copter.parm (the later file wins)."""
    workdir.mkdir(parents=True, exist_ok=True)
    n = _instance(_arducopter_ports)
    companion_port = free_udp_port()
    defaults = str(sitl.defaults)
    if extra_params:
        extra = workdir / "extra.parm"
        extra.write_text("".join(f"{k} {v}\n" for k, v in extra_params.items()), encoding="utf-8")
        defaults += f",{extra}"
    command = [str(sitl.binary), "--model", "quad", "--speedup", str(speedup), f"-I{n}"]
    command += ["--wipe", "--defaults", defaults]
    command += ["--serial0", f"udpclient:127.0.0.1:{companion_port}"]
    if home is not None:
        command += ["--home", home]
    log_path = workdir / "arducopter.log"
    with log_path.open("wb") as log:
        process = subprocess.Popen(
            command, cwd=workdir, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL
        )
    return RunningSitl(
        process=process,
        workdir=workdir,
        instance=n,
        companion_url=f"udpin:127.0.0.1:{companion_port}",
        observer_url=f"tcp:127.0.0.1:{5762 + 10 * n}",
        system_id=1,
        log_path=log_path,
    )


def _px4_ports(n: int) -> tuple[list[int], list[int]]:
    # ROMFS/px4fmu_common/init.d-posix/px4-rc.mavlink: the onboard link on 14580 + N sending to
    # 14540 + N, the GCS link on 18570 + N sending to 14550; px4-rc.simulator: 4560 + N (TCP).
    return [4560 + n], [14580 + n, 14540 + n, 18570 + n, 13030 + n, 13280 + n]


def _px4_bin(sitl: Px4Sitl, bin_dir: Path) -> Path:
    """A bin folder of our own where every `px4-<module>` is a link to `px4`.

    PX4's startup script (etc/init.d-posix/rcS) runs `px4-param`, `px4-mavlink`, ... as commands
    found on PATH next to the binary; a build copied without its symlinks (as in ../shared/peers,
    where they are 3-byte files) fails every one of them with "Permission denied" and comes up
    without its parameters and with its MAVLink ports wrong. Links made here restore them.
    """
    bin_dir.mkdir(parents=True, exist_ok=True)
    binary = bin_dir / "px4"
    if not binary.exists():
        binary.symlink_to(sitl.binary)
    for entry in sitl.binary.parent.iterdir():
        target = bin_dir / entry.name
        if entry.name == "px4" or target.exists():
            continue
        if entry.name.startswith("px4-") and not entry.name.endswith(".sh"):
            target.symlink_to("px4")
        else:
            target.symlink_to(entry)
    return binary


def start_px4(
    sitl: Px4Sitl, workdir: Path, speed_factor: float = 1.0, extra_env: dict[str, str] | None = None
) -> RunningSitl:
    """PX4 SITL with its SIH quad in a fresh working folder; the daemon listens on 14540 + N
    (`udpin`), the observer talks to the GCS link on 18570 + N (PX4 answers the sender)."""
    workdir.mkdir(parents=True, exist_ok=True)
    binary = _px4_bin(sitl, workdir / "bin")
    n = _instance(_px4_ports)
    env = {**os.environ, "PX4_SIM_MODEL": "sihsim_quadx", "PX4_SIMULATOR": "sihsim"}
    if speed_factor != 1.0:
        env["PX4_SIM_SPEED_FACTOR"] = str(speed_factor)
    env.update(extra_env or {})
    log_path = workdir / "px4.log"
    with log_path.open("wb") as log:
        process = subprocess.Popen(
            [str(binary), "-i", str(n), "-d", str(sitl.etc)],
            cwd=workdir,
            env=env,
            stdout=log,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
        )
    return RunningSitl(
        process=process,
        workdir=workdir,
        instance=n,
        companion_url=f"udpin:127.0.0.1:{14540 + n}",
        observer_url=f"udpout:127.0.0.1:{18570 + n}",
        system_id=n + 1,
        log_path=log_path,
    )
