"""The bench bus: python-can's flags, environment and config file, logged; bit rate explicit."""

from __future__ import annotations

import json
import uuid

import can.util
import pytest

from dbc.mapped.format import example_paths
from hil.bus.config import check_bus_config, resolve_bus_config
from hil.cli.main import build_parser, main
from hil.errors import ConfigError


@pytest.fixture
def can_env(monkeypatch, tmp_path):
    """No CAN_* variables; python-can's config file is tmp_path/.canrc (absent until written)."""
    for var in ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_BITRATE", "CAN_CONFIG"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setenv("HOME", str(tmp_path))
    monkeypatch.setattr(can.util, "CONFIG_FILES", ["~/.canrc"])
    return tmp_path / ".canrc"


def _plant_args(*argv):
    return build_parser().parse_args(["plant", *argv])


def _channel() -> str:
    return f"bus-{uuid.uuid4().hex}"


@pytest.mark.parametrize(
    "iface,channel",
    [("pcan", "PCAN_USBBUS1"), ("kvaser", "0"), ("vector", "0"), ("slcan", "/dev/ttyACM0")],
)
def test_real_adapter_without_bitrate_refused_exit_2(can_env, capsys, iface, channel):
    assert main(["plant", "-i", iface, "-c", channel, "--duration", "0.01"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert f"interface {iface} needs an explicit bit rate" in err[0] and "-b/--bitrate" in err[0]


def test_virtual_and_socketcan_need_no_bitrate(can_env):
    for iface in ("virtual", "socketcan", "udp_multicast"):
        check_bus_config(resolve_bus_config(_plant_args("-i", iface, "-c", "x")))
    with pytest.raises(ConfigError, match="bit rate"):
        check_bus_config(resolve_bus_config(_plant_args("-i", "ixxat", "-c", "0")))
    check_bus_config(
        resolve_bus_config(_plant_args("-i", "pcan", "-c", "PCAN_USBBUS1", "-b", "500000"))
    )


def test_environment_is_honoured_and_named(can_env, monkeypatch):
    monkeypatch.setenv("CAN_INTERFACE", "pcan")
    monkeypatch.setenv("CAN_CHANNEL", "PCAN_USBBUS2")
    monkeypatch.setenv("CAN_BITRATE", "250000")
    cfg = resolve_bus_config(_plant_args())
    assert (cfg.interface, cfg.channel, cfg.bitrate) == ("pcan", "PCAN_USBBUS2", 250000)
    assert cfg.sources == {
        "interface": "environment",
        "channel": "environment",
        "bitrate": "environment",
    }
    check_bus_config(cfg)
    # the command line wins over the environment
    cfg = resolve_bus_config(_plant_args("-c", "PCAN_USBBUS1", "-b", "500000"))
    assert (cfg.channel, cfg.bitrate) == ("PCAN_USBBUS1", 500000)
    assert cfg.sources["channel"] == "command line" and cfg.sources["interface"] == "environment"
    assert cfg.describe() == (
        "interface=pcan channel=PCAN_USBBUS1 bitrate=500000 (interface: "
        "environment; channel, bitrate: command line)"
    )


def test_config_file_is_honoured(can_env):
    can_env.write_text(
        "[default]\ninterface = kvaser\nchannel = 1\nbitrate = 125000\ndriver_mode = silent\n"
    )
    cfg = resolve_bus_config(_plant_args())
    assert (cfg.interface, cfg.channel, cfg.bitrate) == ("kvaser", 1, 125000)
    assert set(cfg.sources.values()) == {"config"}
    assert cfg.extra["driver_mode"] == "silent"
    check_bus_config(cfg)


def test_no_interface_anywhere_is_one_line_exit_2(can_env, capsys):
    assert main(["plant", "--duration", "0.01"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no usable CAN interface" in err[0]


def test_plant_logs_the_resolved_bus_and_puts_it_in_the_summary(can_env, monkeypatch, capsys):
    ch = _channel()
    monkeypatch.setenv("CAN_INTERFACE", "virtual")
    monkeypatch.setenv("CAN_CHANNEL", ch)
    assert main(["plant", "--json", "--duration", "0.02", "--speed", "5"]) == 0
    out, err = capsys.readouterr()
    summary = json.loads(out)
    assert summary["bus"]["interface"] == "virtual" and summary["bus"]["channel"] == ch
    assert summary["bus"]["sources"] == {"interface": "environment", "channel": "environment"}
    assert f"hil plant: bus interface=virtual channel={ch} bitrate=none (virtual)" in err
    assert summary["mapping"] is None and summary["listen_only"] is False


def test_plant_runs_a_mapping_from_the_cli(can_env, capsys):
    mapping, dbc_file = example_paths()
    assert (
        main(
            [
                "plant",
                "--map",
                mapping,
                "--dbc",
                dbc_file,
                "--json",
                "--duration",
                "0.05",
                "--speed",
                "5",
                "--torque-limit",
                "30",
                "-i",
                "virtual",
                "-c",
                _channel(),
            ]
        )
        == 0
    )
    out, err = capsys.readouterr()
    summary = json.loads(out)
    assert summary["mapping"] == mapping
    assert set(summary["frames"]["plant_sent"]) == {
        "ECM_EngData",
        "TCM_GearClutch",
        "VCM_VehData",
        "PIM_MotorState",
        "BECM_Pack",
    }
    assert summary["bench_safety"]["torque_limit_nm"] == 30.0
    assert f"mapping {mapping}" in err and "torque limit 30 Nm" in err


def test_bad_mapping_is_one_line_exit_2(can_env, capsys, edited):
    bad = edited([('signal = "ECM_EngSpd"', 'signal = "ECM_EngSpeed"')])
    assert main(["plant", "--map", str(bad), "-i", "virtual", "-c", _channel()]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert "mapping:" in err[0] and "quantities.engine_speed_rpm: signal 'ECM_EngSpeed'" in err[0]
    assert main(["plant", "--dbc", "x.dbc", "-i", "virtual", "-c", _channel()]) == 2
    assert "--dbc needs --map" in capsys.readouterr().err
