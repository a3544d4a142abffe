"""The run-label language that benchmarks/run.py and benchmarks/report.py share: ``ALGORITHM [COMPONENTS]
[OPTIONS]``, the paper's name of a configuration (``Baseline``, ``HiER+ [HER]``, ``HiER [lambda=ama, hier-ama-m=0]``),
parsed into its canonical Config and the scripts' flags. The grammar: docs/reproducing.md#config-labels.
"""

import os
import re
import sys
import typing
from dataclasses import dataclass, fields

sys.path.append(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))  # the repository root: the agents
from sac_hier import Args  # noqa: E402  (the one source of the flags' choices and defaults)

# canonical name: (hier, ise), in the paper's table order
ALGORITHMS = {"Baseline": (False, False), "HiER": (True, False), "ISE": (False, True), "HiER+": (True, True)}
AGENTS = ("sac", "td3", "ddpg")  # report order; SAC labels carry no prefix
COMPONENTS = ("HER", "PER")
FLAGS = {f.name: f for f in fields(Args)}


def choices(name):
    """The values the scripts' Args allow for a Literal flag (Optional[Literal[...]] too)."""
    kind = FLAGS[name].type
    if typing.get_origin(kind) is typing.Union:  # Optional[Literal[...]]
        kind = typing.get_args(kind)[0]
    return typing.get_args(kind)


LAMBDA_MODES = choices("hier_lambda_mode")
XI_MODES = choices("hier_xi_mode")
ISE_MODES = tuple(m for m in choices("ise") if m != "none")  # the curricula an ISE or HiER+ label may name
DEFAULT_LAMBDA_FIX = FLAGS["hier_lambda_fix"].default
DEFAULT_XI = FLAGS["hier_xi"].default
# flags the label grammar or benchmarks/run.py sets: neither a raw option nor --extra may name them
RESERVED = set(
    "her per hier ise hier-lambda-mode hier-lambda-fix hier-xi-mode hier-xi env-id seed total-timesteps eval-freq "
    "eval-episodes checkpoint-freq runs-dir run-name resume".split()
)
FLAG_NAME = re.compile(r"^[a-z][a-z0-9]*(-[a-z0-9]+)*$")


def reserved(flag):
    """Is --flag one that the label grammar or benchmarks/run.py sets (RESERVED, also as --no-flag)?"""
    return flag in RESERVED or flag.startswith("no-") and flag[3:] in RESERVED


def _flag(name, value):
    """``--name value``; ``--name=value`` when the value starts with '-' so it cannot read as a flag."""
    return [f"--{name}={value}"] if value.startswith("-") else [f"--{name}", value]


@dataclass(frozen=True)
class Config:
    algorithm: str  # canonical: Baseline, HiER, ISE, HiER+
    her: bool
    per: bool
    options: tuple = ()  # canonical ((key, value), ...), paper defaults dropped

    @property
    def hier(self):
        return ALGORITHMS[self.algorithm][0]

    @property
    def ise(self):
        return ALGORITHMS[self.algorithm][1]

    @property
    def components(self):
        return [c for c, on in zip(COMPONENTS, (self.her, self.per)) if on]

    @property
    def label(self):
        text = self.algorithm + (f" [{' & '.join(self.components)}]" if self.components else "")
        return text + (" [" + ", ".join(f"{k}={v}" for k, v in self.options) + "]" if self.options else "")

    @property
    def slug(self):
        parts = [self.algorithm.lower().replace("+", "plus")]
        if self.components:
            parts.append("-".join(self.components).lower())
        parts += [re.sub(r"[^a-z0-9.-]", "-", f"{k}-{v}".lower().replace(" ", "-")) for k, v in self.options]
        return "_".join(parts)

    @property
    def flags(self):
        opts = dict(self.options)
        switches = (("her", self.her), ("per", self.per), ("hier", self.hier))
        out = [f"--{flag}" if on else f"--no-{flag}" for flag, on in switches]
        out += ["--ise", opts.get("ise", "self-paced") if self.ise else "none"]
        for key, value in self.options:
            if key in ("lambda", "xi"):
                mode, *num = value.split()
                out += ["--hier-lambda-mode" if key == "lambda" else "--hier-xi-mode", mode]
                out += _flag("hier-lambda-fix" if key == "lambda" else "hier-xi", num[0]) if num else []
            elif value in ("true", "false"):
                out.append(f"--{key}" if value == "true" else f"--no-{key}")
            elif key != "ise":
                out += _flag(key, value)
        return out


def _mode(label, key, value, default):
    """The canonical ``lambda=`` / ``xi=`` value, or None when it is the scripts' default."""
    modes, fix_default = (LAMBDA_MODES, DEFAULT_LAMBDA_FIX) if key == "lambda" else (XI_MODES, DEFAULT_XI)
    words = value.lower().split()
    if not words or words[0] not in modes or len(words) > 2 or (len(words) == 2 and words[0] != "fix"):
        raise ValueError(f"config {label!r}: {key}={value!r}, expected one of {', '.join(modes)} (fix takes a number)")
    num = None
    if len(words) == 2:
        try:
            num = float(words[1])
        except ValueError:
            raise ValueError(f"config {label!r}: {key}: {words[1]!r} is not a number") from None
        if key == "xi" and not 0.0 <= num <= 1.0:
            raise ValueError(f"config {label!r}: xi={value!r}, the share must be in [0, 1]")
    text = words[0] + (f" {num:g}" if num is not None and num != fix_default else "")
    return None if text == default else text


def parse_config(label):
    """A config label (docs/reproducing.md#config-labels) as its canonical Config; ValueError names what is wrong."""
    m = re.fullmatch(r"\s*([A-Za-z]+\+?)\s*((?:\[[^\[\]]*\]\s*)*)", label)
    if not m:
        raise ValueError(f"config {label!r}: expected 'ALGORITHM [COMPONENTS] [key=value, ...]'")
    algorithm = {name.lower(): name for name in ALGORITHMS}.get(m.group(1).lower())
    if algorithm is None:
        raise ValueError(f"config {label!r}: unknown algorithm {m.group(1)!r} (one of {', '.join(ALGORITHMS)})")
    hier, ise = ALGORITHMS[algorithm]
    comps, options = set(), {}
    for body in re.findall(r"\[([^\[\]]*)\]", m.group(2)):
        items = [x.strip() for x in re.split(r"[&,]", body)]
        if not any(items):
            raise ValueError(f"config {label!r}: empty brackets")
        if "=" not in body:  # a components bracket
            if comps:  # a components bracket was read, with at least one component
                raise ValueError(f"config {label!r}: name the components in one bracket, e.g. [HER & PER]")
            for item in items:
                if item.upper() not in COMPONENTS or item.upper() in comps:
                    raise ValueError(f"config {label!r}: bad component {item!r} (HER and/or PER, each once)")
                comps.add(item.upper())
            continue
        for item in (x.strip() for x in body.split(",")):
            if "=" not in item:
                raise ValueError(f"config {label!r}: {item!r} is not key=value (components go in their own bracket)")
            key, value = (s.strip() for s in item.split("=", 1))
            if key.lower() in options:
                raise ValueError(f"config {label!r}: option {key.lower()!r} given twice")
            options[key.lower()] = " ".join(value.split())
    her, per = "HER" in comps, "PER" in comps

    canon = []
    if "lambda" in options or "xi" in options:
        if not hier:
            raise ValueError(f"config {label!r}: lambda= and xi= need HiER or HiER+")
        lam = _mode(label, "lambda", options.pop("lambda", "predefined"), "predefined")
        xi_default = "prioritized" if per else "fix"
        xi = _mode(label, "xi", options.pop("xi", xi_default), xi_default)
        canon += [(key, text) for key, text in (("lambda", lam), ("xi", xi)) if text]
    if "ise" in options:
        value = options.pop("ise").lower()
        if not ise:
            raise ValueError(f"config {label!r}: ise= needs ISE or HiER+")
        if value not in ISE_MODES:
            raise ValueError(f"config {label!r}: ise={value!r}, expected one of {', '.join(ISE_MODES)}")
        if value != "self-paced":
            canon.append(("ise", value))
    for key in sorted(options):
        value = options[key]
        if not FLAG_NAME.match(key):
            raise ValueError(f"config {label!r}: option {key!r} is neither lambda, xi, ise nor a kebab-case flag")
        if reserved(key):
            raise ValueError(f"config {label!r}: --{key} is set by the label or the runner; use the label syntax")
        if not value or " " in value:
            raise ValueError(f"config {label!r}: option {key}={value!r} needs one value without spaces")
        canon.append((key, value))
    return Config(algorithm, her, per, tuple(canon))


def _on(value):
    return str(value).strip().lower() in ("1", "true", "yes", "on", "y", "t")


def run_label(args):
    """The label of a run from its args.json / config.json: ``config`` when set (run.py's label), else the paper's
    name of its flags (``hier``, ``ise``, ``her``, ``per``); a non-SAC run gets its algorithm in front."""
    algo = str(args.get("algo") or "sac").lower()
    label = str(args.get("config") or "").strip()
    if not label:
        ise = str(args.get("ise")).strip().lower() not in ("", "none", "false", "off", "no", "0")
        name = next(n for n, (h, i) in ALGORITHMS.items() if (h, i) == (_on(args.get("hier")), ise))
        label = Config(name, _on(args.get("her")), _on(args.get("per"))).label
    if algo != "sac" and not label.upper().startswith(algo.upper() + " "):
        label = f"{algo.upper()} {label}"
    return label


def split_label(label):
    """(agent, Config or None when the rest is not a label): "TD3 HiER+" -> ("td3", Config("HiER+", ...))."""
    head, _, rest = label.partition(" ")
    agent = head.lower() if head.lower() in AGENTS[1:] else "sac"
    try:
        return agent, parse_config(rest if agent != "sac" else label)
    except ValueError:
        return agent, None


def sort_key(label):
    """The paper's table order: agent, then Baseline / HiER / ISE / HiER+, then none / HER / PER / HER & PER."""
    agent, cfg = split_label(label)
    if cfg is None:
        return (AGENTS.index(agent), 9, 9, label)
    return (AGENTS.index(agent), list(ALGORITHMS).index(cfg.algorithm), cfg.her + 2 * cfg.per, label)


def default_pairs(labels):
    """Every non-Baseline config vs each Baseline config of the same agent and components; then every config with
    options vs the same config without them (an ablation vs its reference, e.g. "HiER [HER] [hier-include-eval=false]"
    vs "HiER [HER]")."""
    parsed = {lbl: split_label(lbl) for lbl in labels}
    family = {lbl: (agent, cfg.her, cfg.per) for lbl, (agent, cfg) in parsed.items() if cfg}
    base = [lbl for lbl in family if parsed[lbl][1].algorithm == "Baseline"]
    pairs = [(x, y) for x in family if x not in base for y in base if family[y] == family[x]]
    plain = {(*family[lbl], parsed[lbl][1].algorithm): lbl for lbl in family if not parsed[lbl][1].options}
    for lbl in family:
        reference = plain.get((*family[lbl], parsed[lbl][1].algorithm))
        if parsed[lbl][1].options and reference:
            pairs.append((lbl, reference))
    return pairs
