#!/usr/bin/env python3
"""Drive a Tapo camera (or our emulator) with the third-party client pytapo 3.4.30.

Run with the python of a venv that has `pytapo==3.4.30` (see requirements.txt):

    pytapo_client.py --host 127.0.0.1 --port PORT --password PW \
        --mode {secure,legacy,tpap,auto} SCENARIO...

Output contract (stdout, one JSON object per line, nothing else on stdout):

    {"step": "connect", "ok": true, "result": {...negotiated transport...}, "error": null}
    {"step": "<scenario as given>", "ok": bool, "result": <value or null>, "error": <str or null>}

* The first line is always the "connect" step. On failure it has ok=false and the
  script exits with status 2; otherwise every scenario runs, in order, and the exit
  status is 0 even if some scenarios failed (tests look at "ok" per step, because some
  scenarios are expected to fail, e.g. a move while privacy mode is on).
* "error" is pytapo's exception text, e.g.
  "Error: Privacy mode is ON, not able to execute, Response: {...}".

Scenarios: info | move:X,Y | step:ANGLE | privacy:on|off | privacy? | presets |
goto:ID | save:NAME | delete:ID | led:on|off | led? | capability | sleep:SECONDS

Modes (the camera/emulator, not this script, decides which login really happens;
the script checks that pytapo ended up where the mode says and fails "connect" if not):
* secure: transportMethod="pytapo". pytapo sends the encrypt_type 3 probe and uses the
  secure (securePassthrough) login only if the probe is answered with error_code -40413
  and "3" in result.data.encrypt_type.
* legacy: also transportMethod="pytapo" -- pytapo has no switch for the MD5 login; it
  takes it when the probe answer is anything else (old firmware). So the emulator must
  be configured as legacy firmware; this mode then asserts that no secure session was
  made.
* tpap: transportMethod="tpap" (SPAKE2+ login, AES-CCM /ds frames).
* auto: transportMethod left out, so pytapo runs its own detection (discover, and the
  -40211 probe if needed). isKLAP=False in every mode: it skips the plain-HTTP KLAP probe
  (2 s timeout) that only hubs/chimes answer.
"""

import argparse
import json
import sys
import traceback

# Before the client library is imported: it may print to stdout, which
# carries our JSON lines only.
from step_output import emit  # noqa: E402


def _number(text):
    """'10' -> 10, '-2.5' -> -2.5 (moveMotorStep compares the angle numerically)."""
    value = float(text)
    return int(value) if value.is_integer() else value


def _on_off(text):
    if text not in ("on", "off"):
        raise ValueError(f"expected on|off, got {text!r}")
    return text == "on"


def transport_summary(tapo):
    """What pytapo negotiated, read from its transport object (no network traffic)."""
    t = tapo.transport
    summary = {"transport": t.method}
    if t.method == "pytapo":
        # After a login isSecureConnectionCached is True (encrypt_type 3) or False (MD5).
        summary["secure"] = bool(t.isSecureConnectionCached)
        # "sha256" / "md5": which stored password hash matched device_confirm
        # (always "md5" on the legacy login).
        summary["password_hash"] = t.passwordEncryptionMethod
    elif t.method == "tpap":
        # 0: md5hex_lower(password) passcode worked, 1: SHA256HEX(password).
        summary["passcode_index"] = t.passcodeIndex
        summary["user_hash_type"] = (t.tpapInfo or {}).get("user_hash_type")
    return summary


def connect(args):
    from pytapo import Tapo

    kwargs = {
        "controlPort": args.port,
        "isKLAP": False,
        # Route pytapo's own logging to stderr (never stdout, see above).
        "printWarnInformation": lambda msg: print(f"pytapo warning: {msg}", file=sys.stderr),
        "printDebugInformation": (lambda msg: print(f"pytapo: {msg}", file=sys.stderr))
        if args.debug
        else False,
    }
    if args.mode in ("secure", "legacy"):
        kwargs["transportMethod"] = "pytapo"
    elif args.mode == "tpap":
        kwargs["transportMethod"] = "tpap"
    # auto: no transportMethod -> pytapo's detection.

    # The constructor already logs in and sends getDeviceInfo and getPresetConfig.
    tapo = Tapo(args.host, args.user, args.password, **kwargs)
    summary = transport_summary(tapo)
    expected_secure = {"secure": True, "legacy": False}.get(args.mode)
    if expected_secure is not None and summary.get("secure") is not expected_secure:
        raise RuntimeError(
            f"mode {args.mode} expected secure={expected_secure}, pytapo negotiated {summary}"
        )
    if args.mode == "tpap" and summary["transport"] != "tpap":
        raise RuntimeError(f"mode tpap, pytapo negotiated {summary}")
    return tapo, summary


def run_scenario(tapo, scenario):
    """Run one scenario and return its JSON-able result; raise on failure."""
    name, _, arg = scenario.partition(":")
    if name == "info":
        # A fresh getDeviceInfo request (not the copy the constructor cached).
        basic = tapo.getBasicInfo()["device_info"]["basic_info"]
        return {
            "device_model": basic.get("device_model"),
            "sw_version": basic.get("sw_version"),
            "device_type": basic.get("device_type"),
        }
    if name == "move":
        x, y = arg.split(",")
        # pytapo sends str(x)/str(y); pass the text through unchanged.
        return tapo.moveMotor(x.strip(), y.strip())
    if name == "step":
        return tapo.moveMotorStep(_number(arg))
    if name == "privacy":
        return tapo.setPrivacyMode(_on_off(arg))
    if name == "privacy?":
        return tapo.getPrivacyMode()  # e.g. {"enabled": "on"}
    if name == "presets":
        return tapo.getPresets()  # {id: name}, ids as the camera sent them
    if name == "goto":
        # setPreset refreshes the preset list once if ID is unknown, then raises
        # "Preset ID is not set in the app" without sending motorMoveToPreset.
        return tapo.setPreset(arg)
    if name == "save":
        tapo.savePreset(arg)  # addMotorPostion, then getPresetConfig
        return tapo.presets
    if name == "delete":
        tapo.deletePreset(arg)  # same local id check as goto, then getPresetConfig
        return tapo.presets
    if name == "led":
        return tapo.setLEDEnabled(_on_off(arg))
    if name == "led?":
        return tapo.getLED()  # e.g. {"enabled": "on"}
    if name == "sleep":
        # Lets a short emulator session lifetime pass between two steps.
        import time

        time.sleep(float(arg))
        return None
    if name == "capability":
        # Single-method {"method":"get","motor":{"name":["capability"]}}; the reply
        # shape differs by transport (flat over secure/legacy, a sub-response over TPAP).
        return tapo.getMotorCapability()
    raise ValueError(f"unknown scenario {scenario!r}")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--host", required=True)
    parser.add_argument("--port", type=int, required=True)
    parser.add_argument("--user", default="admin")
    parser.add_argument("--password", required=True)
    parser.add_argument("--mode", choices=["secure", "legacy", "tpap", "auto"], required=True)
    parser.add_argument("--debug", action="store_true", help="pytapo debug log to stderr")
    parser.add_argument("scenarios", nargs="*")
    args = parser.parse_args()

    try:
        tapo, summary = connect(args)
    except Exception as err:  # noqa: BLE001 - report any failure as the connect step
        traceback.print_exc(file=sys.stderr)
        emit("connect", False, error=str(err) or repr(err))
        sys.exit(2)
    emit("connect", True, result=summary)

    for scenario in args.scenarios:
        try:
            emit(scenario, True, result=run_scenario(tapo, scenario))
        except Exception as err:  # noqa: BLE001 - one failed step must not stop the rest
            traceback.print_exc(file=sys.stderr)
            emit(scenario, False, error=str(err) or repr(err))
    sys.exit(0)


if __name__ == "__main__":
    main()
