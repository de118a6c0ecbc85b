"""Golden numbers: every rule-based packer on 64 seeded episodes (seed 0) of each box set and rule set, to the printed
digit. A change to the grid, the rules, the box streams or a packer that moves any of them fails here; if the change
is meant, the new values go in with the commit that explains it."""
import pytest

from agents.boxes import load_box_set
from agents.policy import evaluate, get_ruleset, make_policy

# (box set, rules, rotation override) -> packer -> (volume SU %, compactness SU %, boxes placed in all 64 episodes)
GOLDEN = {
    ("env1", "literal", None): {"heuristic": ("36.51", "48.02", 213), "noisy-heuristic": ("23.07", "35.19", 129),
                                "dblf": ("37.81", "51.61", 218), "hm-min": ("38.04", "51.83", 219)},
    ("env2", "paper", None): {"heuristic": ("55.52", "57.39", 672), "noisy-heuristic": ("26.75", "29.24", 320),
                              "dblf": ("59.76", "65.00", 721), "hm-min": ("60.03", "64.11", 725)},
    ("env2r", "paper", None): {"heuristic": ("48.98", "51.36", 584), "noisy-heuristic": ("28.29", "31.13", 336),
                               "dblf": ("60.35", "66.50", 711), "hm-min": ("62.91", "67.95", 742)},
    ("zhao-rs", "zhao2021", False): {"heuristic": ("42.30", "45.09", 693), "noisy-heuristic": ("36.64", "39.67", 605),
                                     "dblf": ("38.50", "51.32", 631), "hm-min": ("38.24", "50.68", 626)},
    ("zhao-rs", "zhao2021", True): {"heuristic": ("44.03", "47.65", 728), "noisy-heuristic": ("38.75", "44.82", 644),
                                    "dblf": ("44.40", "54.61", 729), "hm-min": ("44.85", "54.23", 732)},
}


@pytest.mark.parametrize("key", list(GOLDEN), ids=[f"{e}-{r}-rot{o}" for e, r, o in GOLDEN])
def test_rule_packers_to_the_printed_digit(key):
    env, rules, rot = key
    bs, rs = load_box_set(env), get_ruleset(rules, rotation=rot)
    got = {}
    for name in GOLDEN[key]:
        r = evaluate(make_policy(name, bs, seed=0, reading=rs.reading), bs, 64, seed=0, rules=rs.rules)
        got[name] = (f"{100 * r.su_mean:.2f}", f"{100 * r.compactness_mean:.2f}", sum(r.boxes))
    assert got == GOLDEN[key]
