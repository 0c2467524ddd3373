"""``takead config show``: the resolved config of a preset and its overrides, with each field's help."""

from __future__ import annotations

from takead.app.cli.common import add_preset_args


def cmd_config_show(args) -> int:
    from takead.config_doc import to_yaml
    from takead.presets import load_preset

    preset = load_preset(args.preset, args.set)
    print(f"# takead preset {args.preset}" + "".join(f" --set {s}" for s in args.set))
    print(to_yaml(preset))
    return 0


def add_parsers(sub) -> None:
    c = sub.add_parser("config", help="show the resolved config of a preset (+ --set overrides), every field with its help")
    csub = c.add_subparsers(dest="config_command", title="subcommands", required=True)
    s = csub.add_parser("show", help="print the resolved YAML (a valid preset file: --preset path/to/it.yaml)")
    add_preset_args(s)
    s.set_defaults(fn=cmd_config_show)
    csub.metavar = "{" + ",".join(csub.choices) + "}"
