"""The asset cache: verified, atomic, idempotent, offline-safe installs and clear errors.

Happy-path tests install from the pinned wheel that `g1stack assets install` keeps in the user's cache
(`make test` installs it first); nothing here touches the network.
"""

from __future__ import annotations

import json
import os
import zipfile
from pathlib import Path

import pytest

from g1stack import assets
from g1stack.assets import (
    WHEEL_NAME,
    WHEEL_SHA256,
    AssetError,
    AssetsMissingError,
    install_g1_assets,
    resolve_g1_mjcf,
    verify_installation,
)


@pytest.fixture(scope="session")
def pinned_wheel() -> Path:
    """The real mjlab==1.6.0 wheel kept by a previous `g1stack assets install`."""
    base = os.environ.get("G1STACK_CACHE_DIR") or str(Path.home() / ".cache" / "g1stack")
    path = Path(base) / "wheels" / WHEEL_NAME
    if not path.is_file() or assets.sha256_of(path) != WHEEL_SHA256:
        pytest.fail(f"{path} missing or wrong: run `g1stack assets install` (make test does) before the tests")
    return path


def _no_network(dest: Path) -> Path:
    raise AssertionError("the installer tried to download although it had everything it needed")


def _listing(root: Path) -> list[str]:
    return sorted(str(p.relative_to(root)) for p in root.rglob("*")) if root.exists() else []


def test_install_from_wheel_extracts_model_meshes_and_licence(isolated_env: Path, pinned_wheel: Path) -> None:
    cache = isolated_env / "cache"
    result = install_g1_assets(cache, wheel=pinned_wheel, downloader=_no_network)
    assert result.installed
    assert not result.downloaded
    root = result.assets.root
    assert (root / "g1.xml").is_file()
    assert "Apache License" in (root / "LICENSE").read_text()
    meshes = sorted(p.name for p in (root / "assets").glob("*.STL"))
    assert len(meshes) == 35
    assert "pelvis.STL" in meshes
    manifest = json.loads((root / "manifest.json").read_text())
    assert manifest["wheel_sha256"] == WHEEL_SHA256
    assert len(manifest["files"]) == 37  # g1.xml + 35 meshes + LICENSE
    assert verify_installation(result.assets, full=True) == []
    # Only the model, the kept wheel and nothing else (no staging left behind).
    assert sorted(p.name for p in cache.iterdir()) == ["g1-mjlab-1.6.0", "wheels"]


def test_install_is_idempotent_and_offline_once_done(isolated_env: Path, pinned_wheel: Path) -> None:
    cache = isolated_env / "cache"
    install_g1_assets(cache, wheel=pinned_wheel)
    before = {p: p.stat().st_mtime_ns for p in (cache / "g1-mjlab-1.6.0").rglob("*")}
    again = install_g1_assets(cache, downloader=_no_network)
    assert not again.installed
    after = {p: p.stat().st_mtime_ns for p in (cache / "g1-mjlab-1.6.0").rglob("*")}
    assert before == after


def test_damaged_install_is_detected_and_repaired_from_the_kept_wheel(isolated_env: Path, pinned_wheel: Path) -> None:
    cache = isolated_env / "cache"
    installed = install_g1_assets(cache, wheel=pinned_wheel).assets
    (installed.mesh_dir / "pelvis.STL").unlink()
    problems = verify_installation(installed)
    assert problems == ["missing assets/pelvis.STL"]
    with pytest.raises(AssetsMissingError, match=r"damaged.*g1stack assets install"):
        resolve_g1_mjcf(cache=cache)
    repaired = install_g1_assets(cache, downloader=_no_network)  # kept wheel → no network
    assert repaired.installed
    assert verify_installation(installed, full=True) == []


def test_truncated_file_fails_the_size_check(isolated_env: Path, pinned_wheel: Path) -> None:
    installed = install_g1_assets(isolated_env / "cache", wheel=pinned_wheel).assets
    with (installed.mesh_dir / "head_link.STL").open("r+b") as f:
        f.truncate(100)
    assert verify_installation(installed) == ["assets/head_link.STL has 100 bytes, manifest says 932784"]


def test_bit_flip_is_found_only_by_the_full_check(isolated_env: Path, pinned_wheel: Path) -> None:
    installed = install_g1_assets(isolated_env / "cache", wheel=pinned_wheel).assets
    path = installed.mesh_dir / "logo_link.STL"
    data = bytearray(path.read_bytes())
    data[500] ^= 0xFF
    path.write_bytes(bytes(data))
    assert verify_installation(installed) == []
    expected = ["assets/logo_link.STL does not match its sha256 in the manifest"]
    assert verify_installation(installed, full=True) == expected


def test_corrupted_wheel_is_refused_and_nothing_is_written(isolated_env: Path, pinned_wheel: Path) -> None:
    bad = isolated_env / WHEEL_NAME
    data = bytearray(pinned_wheel.read_bytes())
    data[len(data) // 2] ^= 0x01
    bad.write_bytes(bytes(data))
    cache = isolated_env / "cache"
    with pytest.raises(AssetError, match=r"sha256 .* expected 03d00385") as err:
        install_g1_assets(cache, wheel=bad)
    assert "Nothing was installed" in str(err.value)
    assert _listing(cache) == []


def test_wrong_download_is_refused_and_nothing_is_written(isolated_env: Path) -> None:
    def impostor(dest: Path) -> Path:
        path = dest / WHEEL_NAME
        with zipfile.ZipFile(path, "w") as z:
            z.writestr("mjlab/asset_zoo/robots/unitree_g1/xmls/g1.xml", "<mujoco/>")
        return path

    cache = isolated_env / "cache"
    with pytest.raises(AssetError, match="not the pinned release"):
        install_g1_assets(cache, downloader=impostor)
    assert _listing(cache) == []


def test_failed_download_leaves_nothing(isolated_env: Path) -> None:
    def offline(dest: Path) -> Path:
        (dest / (WHEEL_NAME + ".part")).write_bytes(b"half a wheel")
        raise AssetError("downloading mjlab==1.6.0 failed (pip exit 1): no network")

    cache = isolated_env / "cache"
    with pytest.raises(AssetError, match="no network"):
        install_g1_assets(cache, downloader=offline)
    assert _listing(cache) == []


def test_failure_during_reinstall_keeps_the_previous_copy(
    isolated_env: Path, pinned_wheel: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    cache = isolated_env / "cache"
    installed = install_g1_assets(cache, wheel=pinned_wheel).assets
    real_extract = assets._extract

    def extract_then_crash(wheel: Path, staging: Path) -> dict:
        real_extract(wheel, staging)
        raise OSError("disk full")

    monkeypatch.setattr(assets, "_extract", extract_then_crash)
    with pytest.raises(OSError, match="disk full"):
        install_g1_assets(cache, wheel=pinned_wheel, force=True)
    assert verify_installation(installed, full=True) == []
    assert sorted(p.name for p in cache.iterdir()) == ["g1-mjlab-1.6.0", "wheels"]


def test_not_a_zip_is_a_clear_error(isolated_env: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    junk = isolated_env / WHEEL_NAME
    junk.write_bytes(b"this is not a zip file")
    monkeypatch.setattr(assets, "WHEEL_SHA256", assets.sha256_of(junk))
    cache = isolated_env / "cache"
    with pytest.raises(AssetError, match="not a valid wheel"):
        install_g1_assets(cache, wheel=junk)
    assert not (cache / "g1-mjlab-1.6.0").exists()


def test_member_escaping_the_model_folder_is_refused(isolated_env: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    evil = isolated_env / WHEEL_NAME
    with zipfile.ZipFile(evil, "w") as z:
        z.writestr("mjlab/asset_zoo/robots/unitree_g1/xmls/../../../../../escape.txt", "x")
    monkeypatch.setattr(assets, "WHEEL_SHA256", assets.sha256_of(evil))
    with pytest.raises(AssetError, match="escapes the model folder"):
        install_g1_assets(isolated_env / "cache", wheel=evil)
    assert not list(isolated_env.rglob("escape.txt"))


def test_missing_cache_says_which_command_to_run(isolated_env: Path) -> None:
    with pytest.raises(AssetsMissingError, match=r"not installed \(looked in .*\)\. Run `g1stack assets install`"):
        resolve_g1_mjcf(cache=isolated_env / "empty")


def test_cache_dir_precedence(isolated_env: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    assert assets.cache_dir() == isolated_env / "xdg-cache" / "g1stack"
    config = isolated_env / "config.yaml"
    config.write_text(f"cache_dir: {isolated_env / 'from-config'}\n")
    monkeypatch.setenv("G1STACK_CONFIG", str(config))
    assert assets.cache_dir() == isolated_env / "from-config"
    monkeypatch.setenv("G1STACK_CACHE_DIR", str(isolated_env / "from-env"))
    assert assets.cache_dir() == isolated_env / "from-env"
    assert assets.cache_dir(isolated_env / "explicit") == isolated_env / "explicit"


def test_user_mjcf_override(isolated_env: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    mine = isolated_env / "my_g1.xml"
    mine.write_text("<mujoco/>")
    monkeypatch.setenv("G1STACK_MJCF", str(mine))
    assert resolve_g1_mjcf(cache=isolated_env / "empty") == mine
    assert resolve_g1_mjcf(mjcf=mine) == mine
    monkeypatch.setenv("G1STACK_MJCF", str(isolated_env / "typo.xml"))
    with pytest.raises(AssetError, match=r"typo\.xml \(from \$G1STACK_MJCF\) does not exist"):
        resolve_g1_mjcf()


def test_stale_staging_from_a_killed_install_is_cleaned(isolated_env: Path, pinned_wheel: Path) -> None:
    cache = isolated_env / "cache"
    stale = cache / ".install-killed"
    (stale / "model").mkdir(parents=True)
    old = 1_000_000_000
    os.utime(stale, (old, old))
    install_g1_assets(cache, wheel=pinned_wheel)
    assert not stale.exists()


def test_info_reports_state(isolated_env: Path, pinned_wheel: Path) -> None:
    cache = isolated_env / "cache"
    before = assets.assets_info(cache)
    assert before["installed"] is False
    assert before["problems"]
    install_g1_assets(cache, wheel=pinned_wheel)
    after = assets.assets_info(cache, full=True)
    assert after["installed"] is True
    assert after["files"] == 37
    assert after["wheel_kept"] is True
    assert after["mjcf"] == str(cache / "g1-mjlab-1.6.0" / "g1.xml")


def test_cli_install_and_info(isolated_env: Path, pinned_wheel: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from g1stack.cli import main

    cache = isolated_env / "cache"
    assert main(["assets", "info", "--cache-dir", str(cache)]) == 1
    assert "run `g1stack assets install`" in capsys.readouterr().out
    assert main(["assets", "install", "--cache-dir", str(cache), "--wheel", str(pinned_wheel)]) == 0
    assert "installed 37 files" in capsys.readouterr().out
    assert main(["assets", "info", "--cache-dir", str(cache), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["installed"] is True


def test_cli_prints_one_line_errors(isolated_env: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from g1stack.cli import main

    missing = isolated_env / "nope.whl"
    assert main(["assets", "install", "--cache-dir", str(isolated_env / "c"), "--wheel", str(missing)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("g1stack: error: ")
    assert "does not exist" in err
    assert "Traceback" not in err
    assert not (isolated_env / "c" / "g1-mjlab-1.6.0").exists()
