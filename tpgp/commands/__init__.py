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
