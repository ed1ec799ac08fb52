"""The Gauss-Seidel step order of a system, from its connections and its FMUs' ModelStructure.

The master's Gauss-Seidel (docs/design.md, "Sampling semantics") gives every input the value
that holds over [t_k, t_k+1):
- an output that the modelDescription's ModelStructure declares independent of the FMU's
  inputs (``dependencies`` present and naming no input; every output of an FMU without
  inputs) is a state or a function of time: after doStep(t_k) it is the value at t_k+1, so its
  consumers step *before* its FMU and read it at t_k;
- any other output may be fed through from the inputs (FMI: a missing ``dependencies`` means
  "depends on every input"): after doStep(t_k) it is the value computed from the inputs at
  t_k, so its consumers step *after* its FMU.

Each connection between two components thus says which steps first. A feedback loop whose
every connection says "after" (an algebraic loop as far as the declarations tell) has no
order: the user gives one (``order``, e.g. ``--order A,B``), which decides between the
components it names; the error that asks for it names the loop's components. Ties go to the
component that comes first in the system. Jacobi needs no order.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

from .errors import ConfigurationError


def _description_xml(fmu: Path) -> ET.Element:
    if fmu.is_dir():
        return ET.parse(fmu / "modelDescription.xml").getroot()
    with zipfile.ZipFile(fmu) as zf:
        return ET.fromstring(zf.read("modelDescription.xml"))


def independent_outputs(fmu: str | Path) -> set:
    """The names of the outputs that the FMU's ModelStructure declares independent of its
    inputs (FMI 2.0 and 3.0; an FMI 3.0 array's elements ``y[1]``.. by the array's name ``y``):
    every output when the FMU has no input."""
    root = _description_xml(Path(fmu))
    if root.get("fmiVersion", "").startswith("2."):
        variables = root.findall("ModelVariables/ScalarVariable")
        by_ref = {str(i): v for i, v in enumerate(variables, start=1)}
        unknowns = [(by_ref.get(u.get("index")), u.get("dependencies"))
                    for u in root.findall("ModelStructure/Outputs/Unknown")]
    else:
        variables = list(root.find("ModelVariables") or [])
        by_ref = {v.get("valueReference"): v for v in variables}
        unknowns = [(by_ref.get(u.get("valueReference")), u.get("dependencies"))
                    for u in root.findall("ModelStructure/Output")]
    outputs = {v.get("name") for v in variables if v.get("causality") == "output"}
    if not any(v.get("causality") == "input" for v in variables):
        return outputs
    free = set()
    for var, deps in unknowns:
        if var is None or deps is None:
            continue
        if all(by_ref.get(d) is None or by_ref[d].get("causality") != "input"
               for d in deps.split()):
            free.add(var.get("name"))
    return free


def _after(c, independent: dict) -> tuple:
    """(first, second) of a connection between two components: who steps first."""
    declared = independent.get(c.src, set())
    if c.src_var in declared or c.src_var.partition("[")[0] in declared:
        return c.dst, c.src
    return c.src, c.dst


def gauss_seidel_order(names: list, connections, independent: dict,
                       order: list | tuple | None = None) -> tuple:
    """The step order of the components ``names`` (in system order) joined by
    ``connections`` (cosim.engine.system.Connection), where ``independent`` is
    {component: its outputs declared independent of its inputs} and ``order`` the user's order
    of some components (it decides between them). ConfigurationError naming the components
    of a loop that nothing orders, or an ``order`` that names unknown components."""
    order = list(order or ())
    unknown = [n for n in order if n not in names]
    if unknown or len(set(order)) < len(order):
        raise ConfigurationError(f"--order {','.join(order)}: "
                                 + (f"no component named {', '.join(map(repr, unknown))} "
                                    if unknown else "a component is named twice ")
                                 + f"(components: {', '.join(names)})")
    rank = {n: i for i, n in enumerate(order)}
    before = {n: set() for n in names}          # before[b] = components that step before b
    for c in connections:
        if c.src == c.dst or c.src not in before or c.dst not in before:
            continue
        first, second = _after(c, independent)
        if first in rank and second in rank and rank[first] > rank[second]:
            continue                            # the user's order decides between them
        before[second].add(first)
    for a, b in zip(order, order[1:]):
        before[b].add(a)
    done, result = set(), []
    while len(result) < len(names):
        ready = [n for n in names if n not in done and before[n] <= done]
        if not ready:
            loop = _loop([n for n in names if n not in done], before)
            raise ConfigurationError(
                f"the Gauss-Seidel order is open: {', '.join(loop)} form a feedback loop "
                f"that no ModelStructure declaration breaks (each feeds the next through an "
                f"output not declared independent of its inputs); give the order, e.g. "
                f"--order {','.join(loop)} (or use --algorithm jacobi)")
        done.add(ready[0])
        result.append(ready[0])
    return tuple(result)


def _loop(left: list, before: dict) -> list:
    """The components of one loop among ``left`` (each waits for the next), in system
    order."""
    start, path = left[0], []
    node = start
    while node not in path:     # follow a waiting edge inside ``left`` until it closes
        path.append(node)
        node = next(n for n in left if n in before[node])
    loop = path[path.index(node):]
    return [n for n in left if n in loop]
