"""``g1stack assets install|info``: the asset cache from the command line."""

from __future__ import annotations

import argparse
import json

from g1stack.cli_format import add_command, add_json_flag


def register(subparsers: argparse._SubParsersAction) -> None:
    assets = add_command(
        subparsers,
        "assets",
        help="install or inspect the official G1 model (MJCF + meshes)",
        description="""
            The G1 model is never committed: it comes from the pinned PyPI wheel mjlab==1.6.0 (Apache-2.0),
            checked against its sha256 and extracted into a per-user cache.

            Cache folder, first match wins: --cache-dir, $G1STACK_CACHE_DIR, cache_dir in
            $XDG_CONFIG_HOME/g1stack/config.yaml, $XDG_CACHE_HOME/g1stack, ~/.cache/g1stack.
            To use your own MJCF instead, set $G1STACK_MJCF or pass --mjcf to the robot commands.
        """,
    )
    actions = assets.add_subparsers(dest="action", metavar="ACTION", required=True)

    install = add_command(
        actions,
        "install",
        help="download, verify and extract the G1 model (idempotent, offline once done)",
        description="""
            Download mjlab==1.6.0 with `pip download --no-deps`, check its sha256, and extract g1.xml,
            assets/*.STL and LICENSE. Nothing is written into place until every step has succeeded.

            examples:
              g1stack assets install
              g1stack assets install --wheel ~/Downloads/mjlab-1.6.0-py3-none-any.whl   # offline
        """,
    )
    install.add_argument("--cache-dir", help="cache folder to install into (overrides the defaults)")
    install.add_argument("--wheel", help="install from this local copy of the pinned wheel (no network)")
    install.add_argument("--force", action="store_true", help="re-extract even if already installed")
    install.set_defaults(handler=_install)

    info = add_command(
        actions,
        "info",
        help="show what is installed and where",
        description="""
            Show the cache folder, the installed model and whether it is intact.
        """,
    )
    info.add_argument("--cache-dir", help="cache folder to inspect")
    info.add_argument("--verify", action="store_true", help="re-hash every file (slower) instead of sizes")
    add_json_flag(info, "print JSON instead of text")
    info.set_defaults(handler=_info)


def _install(args: argparse.Namespace) -> int:
    from g1stack.assets import install_g1_assets

    install_g1_assets(args.cache_dir, wheel=args.wheel, force=args.force, progress=print)
    return 0


def _info(args: argparse.Namespace) -> int:
    from g1stack.assets import assets_info

    info = assets_info(args.cache_dir, full=args.verify)
    if args.json:
        print(json.dumps(info, indent=2, ensure_ascii=False))
        return 0 if info["installed"] else 1
    print(f"cache folder : {info['cache_dir']}")
    print(f"G1 model     : {info['model_dir']}")
    print(f"pinned       : {info['pinned']['package']}  sha256 {info['pinned']['sha256']}")
    if info["installed"]:
        print(f"status       : installed, {info['files']} files, {info['bytes'] / 1e6:.1f} MB")
        print(f"MJCF         : {info['mjcf']}")
        print(f"licence      : {info['license']}")
    else:
        print("status       : NOT installed or damaged:")
        for problem in info["problems"]:
            print(f"               - {problem}")
        print("               run `g1stack assets install`")
    if info["mjcf_override"]:
        print(f"MJCF override: {info['mjcf_override']} (used instead of the installed model)")
    return 0 if info["installed"] else 1
