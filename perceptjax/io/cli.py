"""Hydra entry points that reject bad input with one line, before any work is done.

:func:`experiment_main` turns ``run(cfg, outdir)`` into a script's ``main()``. Before Hydra
creates the run folder, the command line is checked: the config is composed with the
overrides (each value of a ``-m`` sweep once) and parsed into the experiment's schema with
:func:`perceptjax.io.config.parse_config`. A bad override — a misspelt key, a value of the
wrong type or out of range, an unknown config-group option, a syntax error — ends the
process with exit status 2 and one line on stderr::

    error: sensor.gamma: got -3 , expected a number > 0
    error: sensor.gama: no such config key, expected one of sensor.gamma (closest)

and no output folder, checkpoint or compilation is made. ``HYDRA_FULL_ERROR=1`` re-raises
the underlying exception with its traceback instead.

Usage (in ``experiments/<name>.py``)::

    def run(cfg: MyStudyConfig, outdir: str) -> dict: ...

    main = experiment_main(run, "../configs/my_study", "my_study", MyStudyConfig)

    if __name__ == "__main__":
        main()
"""

import os
import sys
from collections.abc import Callable, Sequence

from perceptjax.io.config import ConfigError, closest_keys, config_leaves, parse_config

__all__ = ["check_overrides", "experiment_main"]


def _full_error() -> bool:
    return os.environ.get("HYDRA_FULL_ERROR", "") not in ("", "0")


def _fail(err: ConfigError, cause: BaseException | None = None):
    if _full_error():
        raise err from cause
    print(f"error: {err}", file=sys.stderr, flush=True)
    raise SystemExit(2)


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def _expand(overrides: Sequence[str]) -> list[list[str]]:
    """The override lists to check: the overrides with every sweep at its first value,
    then one list per further value of each sweep (the others at their first value)."""
    from hydra.core.override_parser.overrides_parser import OverridesParser

    parsed = OverridesParser.create().parse_overrides(list(overrides))
    choices = []
    for o in parsed:
        if o.is_sweep_override():
            try:
                values = list(o.sweep_string_iterator())
            except Exception:  # glob / interval sweeps: left to the jobs' own check
                continue
            choices.append([f"{o.get_key_element()}={v}" for v in values] or [o.input_line])
        else:
            choices.append([o.input_line])
    first = [c[0] for c in choices]
    out = [first]
    for i, c in enumerate(choices):
        out += [first[:i] + [v] + first[i + 1 :] for v in c[1:]]
    return out


def _override_key(line: str) -> str:
    return line.split("=", 1)[0].lstrip("+~")


def _composition_error(exc: Exception, overrides: Sequence[str], schema) -> ConfigError:
    """A Hydra composition error as a :class:`ConfigError` on the override's key."""
    from hydra.errors import MissingConfigException, OverrideParseException
    from omegaconf.errors import ConfigAttributeError, ConfigKeyError

    cause = exc.__cause__
    if isinstance(cause, ConfigAttributeError | ConfigKeyError) or "Could not override" in str(exc):
        key = getattr(cause, "full_key", None) or str(exc).split("'")[1]
        leaves = [k for k, _ in config_leaves(schema)]
        if key in leaves:  # a schema key that the config files leave at its default
            return ConfigError(
                key, "is not in the config files (it keeps its default)", f"+{key}=<value>"
            )
        near = closest_keys(key, leaves)
        expected = (
            f"one of {', '.join(near)} (closest)"
            if near
            else "a key of the config, e.g. one of "
            + ", ".join(sorted({k.split(".")[0] for k in leaves}))
        )
        return ConfigError(key, "no such config key", expected)
    if "Config group override must be" in str(exc):  # group=null
        key = next((_override_key(o) for o in overrides if o.endswith("=null")), "<group>")
        return ConfigError(key, "null cannot select a config-group option", f"~{key} to drop it")
    if isinstance(exc, MissingConfigException) and exc.missing_cfg_file:
        group, _, option = str(exc.missing_cfg_file).rpartition("/")
        options = "one of " + ", ".join(exc.options) if exc.options else "an existing option"
        return ConfigError(group or option, f"no config {option!r} in group {group!r}", options)
    if isinstance(exc, OverrideParseException):
        from hydra.core.override_parser.overrides_parser import OverridesParser

        parser = OverridesParser.create()
        for line in overrides:
            try:
                parser.parse_overrides([line])
            except OverrideParseException as e:
                return ConfigError(
                    _override_key(line), f"cannot parse {line!r}: {_one_line(e).split(' See ')[0]}"
                )
    key = ", ".join(_override_key(o) for o in overrides) or "<config>"
    return ConfigError(key, _one_line(exc))


def _with_config_path(argv: list[str], path: str) -> list[str]:
    out, skip = [], False
    for i, a in enumerate(argv):
        if skip:
            skip = False
        elif a in ("--config-path", "-cp") and i + 1 < len(argv):
            out += [a, path]
            skip = True
        elif a.startswith("--config-path="):
            out.append(f"--config-path={path}")
        else:
            out.append(a)
    return out


def check_overrides(
    config_dir: str, config_name: str, overrides: Sequence[str], schema
) -> list[object]:
    """Composes ``config_name`` from ``config_dir`` with ``overrides`` (every sweep value
    once) and parses each result into ``schema``.

    Returns the parsed config objects; raises :class:`ConfigError` naming the key on the
    first bad override.
    """
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra
    from hydra.errors import HydraException
    from omegaconf import OmegaConf

    try:
        variants = _expand(overrides)
    except HydraException as e:
        raise _composition_error(e, overrides, schema) from e
    out = []
    GlobalHydra.instance().clear()
    with initialize_config_dir(os.path.abspath(config_dir), version_base="1.3"):
        for ov in variants:
            try:
                raw = compose(config_name, ov)
            except (HydraException, ValueError, TypeError) as e:
                raise _composition_error(e, ov, schema) from e
            out.append(parse_config(OmegaConf.to_container(raw, resolve=True), schema))
    GlobalHydra.instance().clear()
    return out


def experiment_main(
    run: Callable[[object, str], object], config_path: str, config_name: str, schema
) -> Callable[[], None]:
    """``main()`` of an experiment script: checks the command line (see the module
    docstring), then runs ``run(cfg, outdir)`` under ``hydra.main`` with ``cfg`` parsed
    into ``schema`` and ``outdir`` Hydra's run folder.

    Arguments:
      run: ``(config object, output folder) -> results``.
      config_path: the config folder, relative to the file that defines ``run``.
      config_name: the primary config's name (``--config-name`` overrides it).
      schema: the config's schema (a dataclass or NamedTuple type).
    """
    import hydra
    from hydra.core.hydra_config import HydraConfig
    from omegaconf import DictConfig, OmegaConf

    here = os.path.dirname(os.path.abspath(run.__code__.co_filename))
    config_dir = os.path.normpath(os.path.join(here, config_path))

    def task(raw: DictConfig) -> None:
        try:
            cfg = parse_config(OmegaConf.to_container(raw, resolve=True), schema)
        except ConfigError as e:
            _fail(e)
        run(cfg, HydraConfig.get().runtime.output_dir)

    # Hydra names the job (hydra.job.name, the log file) after the task function's file:
    # make that the experiment script, not this module.
    task.__module__ = run.__module__
    task.__code__ = task.__code__.replace(co_filename=run.__code__.co_filename)
    task = hydra.main(config_path=config_dir, config_name=config_name, version_base="1.3")(task)

    shared = os.path.dirname(config_dir)  # configs/: the launchers in configs/hydra/launcher

    def main() -> None:
        from hydra._internal.utils import get_args_parser

        args = get_args_parser().parse_args(sys.argv[1:])
        if os.path.isdir(os.path.join(shared, "hydra")) and not any(
            o.startswith("hydra.searchpath") for o in args.overrides
        ):
            # the shared launcher configs: one more override, in the overrides' block (or
            # first, when there are none) so that Hydra's own parser reads it as one
            argv = sys.argv[1:]
            at = argv.index(args.overrides[0]) if args.overrides else 0
            sys.argv[1:] = [*argv[:at], f"hydra.searchpath=[file://{shared}]", *argv[at:]]
            args = get_args_parser().parse_args(sys.argv[1:])
        informational = (
            args.help,
            args.hydra_help,
            args.cfg,
            args.info,
            args.shell_completion,
            args.experimental_rerun,
            args.config_dir,  # extra search paths: the jobs check their own config
        )
        primary = config_dir
        if args.config_path is not None:
            # relative to the experiment script, as with hydra.main in the script itself
            primary = os.path.join(here, args.config_path)
            sys.argv[1:] = _with_config_path(sys.argv[1:], primary)
        if not any(informational):
            try:
                check_overrides(primary, args.config_name or config_name, args.overrides, schema)
            except ConfigError as e:
                _fail(e, e.__cause__)
        task()

    main.__doc__ = run.__doc__
    return main
