"""One registry (drivers.registry) and the by-name mapping of config sections onto each
backend's constructor and settings dataclass (huskyloc.devices): every backend gets what the
hand-written builders used to give it, no device key is silently unused, and a bad setting is a
ConfigError naming the key before any device opens."""

from __future__ import annotations

import dataclasses

import pytest

from drivers.husky.a200 import A200Settings
from drivers.husky.a300_params import A300Params
from drivers.registry import BACKENDS, backend, load_backend
from huskyloc.config import load_config
from huskyloc.devices import CONFIG_KEYS, backend_arguments, open_devices
from huskyloc.errors import ConfigError


def test_a200_gets_every_setting_from_its_section_and_the_base_section() -> None:
    config = load_config(None, ["base.backend=a200", "base.a200.subscription_hz=40.4", "base.command_rate_hz=30",
                                "base.a200.url=/dev/ttyUSB7", "base.a200.reconnect_backoff_max_s=7"])
    args = backend_arguments(config, "base", "a200")
    a200, base = config.base.a200, config.base
    assert args == {"url": "/dev/ttyUSB7", "cmd_timeout_s": base.cmd_timeout_s, "settings": A200Settings(
        baudrate=a200.baudrate, track_width_m=a200.track_width_m, skid_multiplier=a200.skid_multiplier,
        max_speed_mps=a200.max_speed_mps, max_accel_mps2=a200.max_accel_mps2,
        max_linear_mps=base.max_linear_mps, max_angular_radps=base.max_angular_radps,
        encoder_hz=40.4, safety_hz=a200.safety_hz, status_hz=a200.status_hz,
        command_rate_hz=30.0, ack_timeout_s=a200.ack_timeout_s, ack_retries=a200.ack_retries,
        ack_match=a200.ack_match, connect_timeout_s=a200.connect_timeout_s,
        reconnect_backoff_s=a200.reconnect_backoff_s, reconnect_backoff_max_s=7.0,
        silence_timeout_s=a200.silence_timeout_s, jump_guard_m=a200.jump_guard_m)}


def test_a300_gets_its_params_and_bus() -> None:
    config = load_config(None, ["base.backend=a300", "base.a300.interface=virtual", "base.a300.channel=x",
                                "base.a300.estop_flag_bit=4", "base.max_linear_mps=1.5"])
    args = backend_arguments(config, "base", "a300")
    a300 = config.base.a300
    assert args["interface"] == "virtual" and args["channel"] == "x" and args["bitrate"] == a300.bitrate
    assert args["params"] == A300Params(
        wheel_radius_m=a300.wheel_radius_m, track_width_m=a300.track_width_m, skid_multiplier=a300.skid_multiplier,
        max_linear_mps=1.5, max_angular_radps=config.base.max_angular_radps, max_accel_mps2=a300.max_accel_mps2,
        command_rate_hz=config.base.command_rate_hz, feedback_timeout_s=a300.feedback_timeout_s,
        protection_period_s=a300.protection_period_s, estop_flag_bit=4, feedback_sign=a300.feedback_sign,
        reconnect_backoff_s=a300.reconnect_backoff_s, connect_timeout_s=a300.connect_timeout_s)


def test_keyword_backends_get_their_section_by_name() -> None:
    config = load_config(None, ["beacon.backend=marvelmind", "beacon.address=9", "camera.backend=replay",
                                "camera.replay_dataset=data/x", "camera.replay_speed=2"])
    cfg = config.beacon
    assert backend_arguments(config, "beacon", "marvelmind") == {
        "url": cfg.url, "address": 9, "baudrate": cfg.baudrate, "read_timeout_s": cfg.read_timeout_s,
        "stall_limit_s": cfg.stall_limit_s, "silence_warn_s": cfg.silence_warn_s,
        "reconnect_backoff_s": cfg.reconnect_backoff_s, "reconnect_backoff_max_s": cfg.reconnect_backoff_max_s,
        "latency_compensation": cfg.latency_compensation, "ack_user_frames": cfg.ack_user_frames}
    assert backend_arguments(config, "camera", "replay") == {"dataset": "data/x", "speed": 2.0, "loop": False}
    cam = config.camera
    assert backend_arguments(config, "camera", "v4l2") == {
        "device": cam.device, "width": cam.width, "height": cam.height, "fps": cam.fps, "fourcc": cam.fourcc,
        "buffers": cam.buffers, "strict_mode": cam.strict_mode, "timestamp": cam.timestamp,
        "reconnect_backoff_s": cam.reconnect_backoff_s, "reconnect_backoff_max_s": cam.reconnect_backoff_max_s,
        "grab_timeout_s": cam.grab_timeout_s}


def test_sim_backends_get_the_sim_and_pose_keys() -> None:
    pytest.importorskip("mujoco")
    config = load_config(None, ["sim.beacon_noise_m=0.03", "pose.beacon_offset_m=[0.1, 0.0]"])
    assert backend_arguments(config, "base", "sim") == {"cmd_timeout_s": config.base.cmd_timeout_s}
    beacon = backend_arguments(config, "beacon", "sim")
    assert beacon["noise_m"] == 0.03 and beacon["mount_offset_m"] == (0.1, 0.0)
    assert beacon["rate_hz"] == config.sim.beacon_rate_hz and beacon["address"] == config.beacon.address
    cam = config.camera
    assert backend_arguments(config, "camera", "sim") == {"width": cam.width, "height": cam.height, "fps": cam.fps}


#: keys of the device sections that are not a driver's business (the service reads them)
SERVICE_KEYS = {"base.backend", "base.reconnect_grace_s", "beacon.backend", "beacon.max_age_s",
                "beacon.reconnect_grace_s", "camera.backend", "camera.read_timeout_s"}


def test_no_device_key_is_silently_unused() -> None:
    # the replay backends need their dataset set; nothing is opened here
    config = load_config(None, ["camera.replay_dataset=d", "beacon.replay_dataset=d"])
    used = set(SERVICE_KEYS) | {key for renames in CONFIG_KEYS.values() for key in renames.values()
                                if isinstance(key, str)}
    used.add("camera.sim_follow")  # computed (a pose follower), see CONFIG_KEYS
    for kind, backends in BACKENDS.items():
        for name in backends:
            if name == "sim":
                continue  # drivers.sim needs MuJoCo; its keys are renamed ones, counted above
            entry = backend(kind, name)
            args = backend_arguments(config, kind, name)
            settings_cls = entry.load_settings()
            names = set(args) | ({f.name for f in dataclasses.fields(settings_cls)} if settings_cls else set())
            for section in (f"{kind}.{name}", kind):
                owner = config
                for part in section.split("."):
                    owner = getattr(owner, part, None)
                if dataclasses.is_dataclass(owner):
                    used |= {f"{section}.{n}" for n in names if hasattr(owner, n)}
    for kind in ("base", "beacon", "camera"):
        for f in dataclasses.fields(getattr(config, kind)):
            value = getattr(getattr(config, kind), f.name)
            if dataclasses.is_dataclass(value):
                for sub in dataclasses.fields(value):
                    assert f"{kind}.{f.name}.{sub.name}" in used, f"{kind}.{f.name}.{sub.name} reaches no driver"
            else:
                assert f"{kind}.{f.name}" in used, f"{kind}.{f.name} reaches no driver"


@pytest.mark.parametrize("section", ["beacon", "camera", "base.a200"])
def test_a_backoff_below_its_start_names_the_key(section: str) -> None:
    with pytest.raises(ConfigError, match=rf"{section}\.reconnect_backoff_max_s: must be >= reconnect_backoff_s"):
        load_config(None, [f"{section}.reconnect_backoff_s=2", f"{section}.reconnect_backoff_max_s=1"])


def test_a_malformed_beacon_url_names_the_key() -> None:
    config = load_config(None, ["beacon.backend=marvelmind", "beacon.url=nosuch://x"])
    with pytest.raises(ConfigError, match=r"beacon\.url: nosuch://x"), open_devices(config, base=False, camera=False):
        pass


def test_unknown_backend_names_the_known_ones() -> None:
    from drivers.errors import DeviceUnavailableError

    with pytest.raises(DeviceUnavailableError, match=r"unknown camera backend 'x' \(known: replay, sim, v4l2\)"):
        load_backend("camera", "x")
