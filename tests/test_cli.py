"""swarm-eval's flags: a setting several controllers take gets a help text and a form true for each of them."""

import dataclasses

import pytest

from swarm_env.evaluation import flags
from swarm_env.evaluation.cli import build_parser
from swarm_env.evaluation.registry import controller_class


def _help(parser, flag):
    (action,) = [a for a in parser._actions if flag in a.option_strings]
    return action


@pytest.mark.parametrize("setting", ["horizon", "faces", "solver", "disturbance_bound", "prune"])
def test_a_shared_flag_says_what_the_setting_is_for_each_controller_that_takes_it(setting):
    parser, owners = build_parser(None)
    text = _help(parser, flags.flag_name(setting)).help
    docs = {name: flags.field_docs(controller_class(name).settings_class)[setting] for name in owners[setting]}
    if len(set(docs.values())) == 1:
        assert text.startswith(next(iter(docs.values())) + " (default: ")
        assert "[" not in text.split(" (default: ")[0]
    else:
        for doc in set(docs.values()):
            names = ", ".join(name for name in owners[setting] if docs[name] == doc)
            assert f"[{names}] {doc}" in text


def test_a_flag_one_owner_takes_as_several_values_takes_them_for_all():
    parser, _ = build_parser(["cbf", "robust"])
    args, unknown = parser.parse_known_args(["--disturbance-bound", "0", "0.0068"])
    assert not unknown and args.disturbance_bound == [0.0, 0.0068]
    robust = controller_class("robust").settings_class
    cbf = controller_class("cbf").settings_class
    assert flags.finish_value(robust, "disturbance_bound", [0.0, 0.0068]) == (0.0, 0.0068)
    # one value stays a number for both, whichever controller's form the flag has
    assert flags.finish_value(robust, "disturbance_bound", [0.01]) == 0.01
    assert flags.finish_value(cbf, "disturbance_bound", [0.01]) == 0.01
    assert "disturbance_bound" in {f.name for f in dataclasses.fields(cbf)}
