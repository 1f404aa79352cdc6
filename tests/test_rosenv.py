"""The ROS environment: variables, the loopback-only Fast DDS profile, the shell script, domain ids."""
import os
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from gait_support import rosenv

ROOT = Path(__file__).resolve().parent.parent
NS = {"d": "http://www.eprosima.com"}


def test_ros_environment_variables(tmp_path):
    env = rosenv.ros_environment(domain_id=17, log_dir=tmp_path)
    assert env == {
        "RMW_IMPLEMENTATION": "rmw_fastrtps_cpp",
        "FASTDDS_DEFAULT_PROFILES_FILE": str(ROOT / "config" / "fastdds_localhost.xml"),
        "ROS_AUTOMATIC_DISCOVERY_RANGE": "SYSTEM_DEFAULT",
        "ROS_DOMAIN_ID": "17",
        "ROS_LOG_DIR": str(tmp_path),
    }
    with pytest.raises(ValueError):
        rosenv.ros_environment(domain_id=300)


def test_defaults_keep_the_environment(monkeypatch, tmp_path):
    monkeypatch.setenv("ROS_DOMAIN_ID", "23")
    monkeypatch.setenv("ROS_LOG_DIR", str(tmp_path))
    env = rosenv.ros_environment()
    assert env["ROS_DOMAIN_ID"] == "23" and env["ROS_LOG_DIR"] == str(tmp_path)
    monkeypatch.delenv("ROS_DOMAIN_ID")
    monkeypatch.delenv("ROS_LOG_DIR")
    monkeypatch.delenv("ROS_HOME", raising=False)
    env = rosenv.ros_environment()
    assert env["ROS_DOMAIN_ID"] == "0"
    assert env["ROS_LOG_DIR"] == str(Path.home() / ".ros" / "log")


def test_rosenv_imports_no_rclpy():
    code = ("import sys, gait_support.rosenv, gait_support.messages, gait_support.bag, "
            "gait_support.topics; assert 'rclpy' not in sys.modules, 'rclpy imported'")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_profile_found_in_installed_share_dir(monkeypatch, tmp_path):
    """Without a checkout next to the package, the profile comes from <prefix>/share/gait_support."""
    share = tmp_path / "share" / "gait_support" / "config"
    share.mkdir(parents=True)
    (share / "fastdds_localhost.xml").write_text("<dds/>")
    monkeypatch.setattr(rosenv, "__file__", str(tmp_path / "site" / "gait_support" / "rosenv.py"))
    monkeypatch.setattr(rosenv.sys, "prefix", str(tmp_path))
    monkeypatch.delenv("AMENT_PREFIX_PATH", raising=False)
    assert rosenv.fastdds_profile() == share / "fastdds_localhost.xml"
    (share / "fastdds_localhost.xml").unlink()
    with pytest.raises(FileNotFoundError, match="fastdds_localhost.xml"):
        rosenv.fastdds_profile()


def test_profile_is_loopback_only():
    root = ET.parse(ROOT / "config" / "fastdds_localhost.xml").getroot()
    part = root.find("d:profiles/d:participant", NS)
    assert part.get("is_default_profile") == "true"
    rtps = part.find("d:rtps", NS)
    assert rtps.findtext("d:useBuiltinTransports", namespaces=NS) == "false"
    ids = [e.text for e in rtps.findall("d:userTransports/d:transport_id", NS)]
    descs = {d.findtext("d:transport_id", namespaces=NS): d
             for d in root.findall("d:profiles/d:transport_descriptors/d:transport_descriptor", NS)}
    types = sorted(descs[i].findtext("d:type", namespaces=NS) for i in ids)
    assert types == ["SHM", "UDPv4"]
    udp = next(descs[i] for i in ids if descs[i].findtext("d:type", namespaces=NS) == "UDPv4")
    assert [a.text for a in udp.findall("d:interfaceWhiteList/d:address", NS)] == ["127.0.0.1"]
    # socket buffers well above the kernel's default 208 KiB (~12 ms of the 1 kHz streams)
    for tag in ("sendBufferSize", "receiveBufferSize"):
        assert int(udp.findtext(f"d:{tag}", namespaces=NS)) >= 2**20, tag
    builtin = rtps.find("d:builtin", NS)
    for lst in ("metatrafficUnicastLocatorList", "initialPeersList"):
        addrs = [a.text for a in builtin.findall(f"d:{lst}/d:locator/d:udpv4/d:address", NS)]
        assert addrs == ["127.0.0.1"], lst
    assert builtin.find("d:metatrafficMulticastLocatorList", NS) is None
    assert builtin.findtext("d:avoid_builtin_multicast", namespaces=NS) == "true"
    la = builtin.find("d:discovery_config/d:leaseAnnouncement", NS)
    assert int(la.findtext("d:sec", namespaces=NS)) + int(la.findtext("d:nanosec", namespaces=NS)) * 1e-9 == 0.5
    dflt = [a.text for a in rtps.findall("d:defaultUnicastLocatorList/d:locator/d:udpv4/d:address", NS)]
    assert dflt == ["127.0.0.1"]


def test_shell_script_matches_python(tmp_path):
    env = {k: v for k, v in os.environ.items() if not k.startswith("ROS_")}
    env["_ROS_WHEELS_BOOTSTRAP_COMPLETE"] = "1"
    env["ROS_DOMAIN_ID"] = "42"
    env["ROS_LOG_DIR"] = str(tmp_path)
    out = subprocess.run(["bash", "-c", f". {ROOT}/scripts/ros_env.sh && env"], env=env,
                         capture_output=True, text=True, check=True).stdout
    got = dict(line.split("=", 1) for line in out.splitlines() if "=" in line)
    want = rosenv.ros_environment(domain_id=42, log_dir=tmp_path)
    for k, v in want.items():
        assert got.get(k) == v, k
    assert "_ROS_WHEELS_BOOTSTRAP_COMPLETE" not in got
    assert str(ROOT / ".venv" / "bin") in got["PATH"].split(":")
    # Executed with a command, it runs the command in that environment.
    out = subprocess.run([f"{ROOT}/scripts/ros_env.sh", "printenv", "RMW_IMPLEMENTATION"], env=env,
                         capture_output=True, text=True, check=True).stdout
    assert out.strip() == "rmw_fastrtps_cpp"


def test_child_environment_keeps_bootstrap_consistent():
    libs = rosenv.ros_library_dirs()
    assert any("ros_rcl_action.libs" in d for d in libs)
    base = {"PATH": "/usr/bin", "_ROS_WHEELS_BOOTSTRAP_COMPLETE": "1"}
    env = rosenv.child_environment(domain_id=3, base=base, EXTRA="1")
    assert env["LD_LIBRARY_PATH"].split(os.pathsep) == libs  # mark without library path: repaired
    assert env["ROS_DOMAIN_ID"] == "3" and env["EXTRA"] == "1" and env["PATH"] == "/usr/bin"
    base["LD_LIBRARY_PATH"] = os.pathsep.join(libs + ["/x/lib"])
    env = rosenv.child_environment(domain_id=3, base=base)
    assert env["LD_LIBRARY_PATH"] == base["LD_LIBRARY_PATH"]  # complete already: unchanged
    base = {"PATH": "/usr/bin", "LD_LIBRARY_PATH": "/x/lib"}  # no mark: the child bootstraps
    assert rosenv.child_environment(base=base)["LD_LIBRARY_PATH"] == "/x/lib"


def test_child_after_opensim_import_still_loads_ros(child_env, monkeypatch):
    """import opensim replaces LD_LIBRARY_PATH with PATH; children must still load librcl*.so."""
    monkeypatch.setenv("LD_LIBRARY_PATH", os.environ["PATH"])  # what opensim/__init__ does
    monkeypatch.setenv("_ROS_WHEELS_BOOTSTRAP_COMPLETE", "1")
    env = rosenv.child_environment()
    subprocess.run([sys.executable, "-c", "import rclpy, gait_support_msgs.msg"], env=env,
                   check=True, timeout=60)
    rosenv.repair_environ()
    subprocess.run([sys.executable, "-c", "import rclpy"], check=True, timeout=60)


def test_child_with_inherited_environment_imports_rclpy(child_env):
    """A child started with the environment whole loads the ROS libraries."""
    subprocess.run([sys.executable, "-c", "import rclpy, gait_support_msgs.msg"], env=child_env,
                   check=True, timeout=60)


def test_session_has_its_own_domain_and_log_dir(ros_session_env, tmp_path_factory):
    dom = int(os.environ["ROS_DOMAIN_ID"])
    assert 1 <= dom <= 100
    assert os.environ["ROS_LOG_DIR"] == ros_session_env["ROS_LOG_DIR"]
    assert str(tmp_path_factory.getbasetemp()) in os.environ["ROS_LOG_DIR"]


def test_domain_ids_are_not_shared():
    import conftest

    if os.environ.get("GAIT_SUPPORT_TEST_DOMAIN_ID"):
        pytest.skip("domain id given by GAIT_SUPPORT_TEST_DOMAIN_ID, not claimed")

    held = int(os.environ["ROS_DOMAIN_ID"])
    again = conftest.claim_domain_id(seed=held - 1)  # would start at the session's own id
    assert again != held and 1 <= again <= 100
    # Another process cannot take either of them.
    code = ("import sys; sys.path.insert(0, %r); import conftest; "
            "print(conftest.claim_domain_id(seed=%d))" % (str(Path(__file__).parent), held - 1))
    other = int(subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                               check=True).stdout)
    assert other not in (held, again)
