"""One module per `tpgp` subcommand; each defines ``add_arguments(parser)`` and ``run(args) -> int``."""

TPGMM_FLAGS = {"n_states": "--tpgmm-states", "reg": "--tpgmm-reg", "control_cost": "--tpgmm-control-cost"}


def tpgmm_overrides(args) -> dict:
    """The TPGMM settings given on the command line (``--tpgmm-states``, ``--tpgmm-reg``,
    ``--tpgmm-control-cost``) as {"n_states", "reg", "control_cost"}, only those given, each
    checked by `skills.tpgmm.TPGMM` itself: a bad value raises a SkillError naming its flag."""
    from skills.errors import SkillError
    from skills.tpgmm import TPGMM

    given = {}
    for key, flag in TPGMM_FLAGS.items():
        value = getattr(args, flag[2:].replace("-", "_"))
        if value is None:
            continue
        try:
            TPGMM(**{key: value})
        except SkillError as e:
            raise SkillError(f"{flag} {value}: {e}") from None
        given[key] = value
    return given


def add_config_arguments(p) -> None:
    """``--config PRESET`` and ``--set KEY=VALUE``: the TPGP settings of a command as data
    (`skills.config`); without them a command runs TPGP's defaults."""
    p.add_argument("--config", metavar="PRESET",
                   help="TPGP preset: a shipped name (default, paper) or a YAML file of TPGP options")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override one TPGP option (repeatable), e.g. --set beta=1.5")


def config_options(args) -> dict:
    """The TPGP options of ``--config`` and ``--set``, checked by `skills.TPGP` before any work (a
    bad value raises a SkillError that names it)."""
    from skills.config import tpgp_options

    options = tpgp_options(getattr(args, "config", None), getattr(args, "overrides", None))
    if options:
        from skills import TPGP

        TPGP(**options)
    return options
