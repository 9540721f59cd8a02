"""The docs stay true: every node parameter documented in docs/nodes.md, every link resolves.

Parameters: the declarations are read from the code the executables run. Each executable of
setup.py's console_scripts is an entry module; the modules it imports (transitively, within
the package) are scanned (AST) for ``declare(node, TABLE)`` calls of nodes.params.declare -
TABLE's keys, read from the imported module, are the declared names - and for direct
``declare_parameter("name", ...)`` calls. docs/nodes.md must have a ``## <executable>``
section for every executable and, for a node, a ``### Parameters`` table whose first column
names each declared parameter in backticks, and no other. A row's default written as one
backticked literal must equal the declared default.

Links: every relative link and image of README.md, CHANGELOG.md and docs/*.md (Markdown
``[text](target)`` and HTML ``href``/``src``) must point at a file or directory of the
repository, and an ``#anchor`` at a heading of the target file (GitHub's slugs).

The README: short, its results table's numbers the same as on the docs page each row links
to, its option list that of demo_sim.sh; docs/ a reading path, each page ending with
"Next:"; pictures small; no development-log wording (issue or item numbers, "was ...").
"""

import ast
import glob
import importlib
import os
import re

from conftest import ROOT

NODES_MD = os.path.join(ROOT, "docs", "nodes.md")
PACKAGES = ("clhbvs_ros", "sim_bridge")
#: Pages the docs link to that are written separately (hand-eye calibration, gain tuning):
#: a link to one of them is accepted while the file is absent, and checked once it exists.
PENDING_PAGES = {"docs/calibration.md", "docs/tuning.md"}
#: The docs' reading path: each page's "Next:" line links to the page after it.
READING_PATH = ["docs/install.md", "docs/demo.md", "docs/scenarios.md", "docs/calibration.md",
                "docs/real_robot.md", "docs/design.md"]


# -- declarations ---------------------------------------------------------------------------
def console_scripts():
    """``{executable: module}`` from setup.py's console_scripts (read with the AST)."""
    tree = ast.parse(open(os.path.join(ROOT, "setup.py"), encoding="utf-8").read())
    for node in ast.walk(tree):
        if isinstance(node, ast.Dict):
            for k, v in zip(node.keys, node.values):
                if isinstance(k, ast.Constant) and k.value == "console_scripts":
                    entries = [ast.literal_eval(e) for e in v.elts]
                    return {e.split("=")[0].strip(): e.split("=")[1].split(":")[0].strip()
                            for e in entries}
    raise AssertionError("setup.py: no console_scripts")


def _module_file(mod):
    base = os.path.join(ROOT, *mod.split("."))
    for path in (base + ".py", os.path.join(base, "__init__.py")):
        if os.path.isfile(path):
            return path
    return None


def _first_party_imports(mod, tree):
    """Package modules imported anywhere in ``tree`` (module ``mod``)."""
    found = set()
    pkg = mod.split(".") if _module_file(mod).endswith("__init__.py") else mod.split(".")[:-1]
    for node in ast.walk(tree):
        names = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                base = ".".join(pkg[:len(pkg) - node.level + 1] + ([base] if base else []))
            names = [base] + [f"{base}.{a.name}" for a in node.names]
        for name in names:
            if name.split(".")[0] in PACKAGES and _module_file(name):
                found.add(name)
    return found


def _declarations_in(mod, tree):
    """(names, problems) declared by the module: declare(node, TABLE) and declare_parameter."""
    names, problems = {}, []
    rel = os.path.relpath(_module_file(mod), ROOT)
    for node in ast.walk(tree):
        if not isinstance(node, ast.Call):
            continue
        func = node.func
        fname = func.id if isinstance(func, ast.Name) else \
            func.attr if isinstance(func, ast.Attribute) else None
        where = f"{rel}:{node.lineno}"
        if fname == "declare" and len(node.args) >= 2 and mod != "clhbvs_ros.nodes.params":
            table = node.args[1]
            label = ast.unparse(table)
            try:     # a module-level expression: PARAMETERS, {**A, **B}, dict(A, **B), ...
                value = eval(compile(ast.Expression(table), rel, "eval"),
                             dict(vars(importlib.import_module(mod))))
            except Exception as exc:                 # noqa: B902 - reported, not hidden
                value = exc
            if not isinstance(value, dict):
                problems.append(f"{where}: declare(..., {label}): not a dict computable from "
                                f"{mod}'s module-level names ({value!r}); the docs test "
                                "cannot read the declared parameters")
                continue
            for name, entry in value.items():
                names[name] = (entry[0], entry[1], f"{rel} {label}")
        elif fname in ("declare_parameter", "declare_parameters") and \
                mod != "clhbvs_ros.nodes.params":
            arg = node.args[0] if node.args else None
            if fname == "declare_parameter" and isinstance(arg, ast.Constant) \
                    and isinstance(arg.value, str):
                default = ast.literal_eval(node.args[1]) if len(node.args) > 1 and \
                    isinstance(node.args[1], ast.Constant) else None
                names[arg.value] = (default, "", where)
            else:
                problems.append(f"{where}: {fname}(...) whose name is not a string literal; "
                                "declare through nodes.params.declare(node, PARAMETERS)")
    return names, problems


def declared_parameters():
    """``{executable: {name: (default, description, where)}}`` for the node executables."""
    out, problems = {}, []
    trees = {}

    def tree(mod):
        if mod not in trees:
            trees[mod] = ast.parse(open(_module_file(mod), encoding="utf-8").read())
        return trees[mod]

    scripts = console_scripts()
    for exe, entry in scripts.items():
        others = set(scripts.values()) - {entry}     # their declarations are theirs
        seen, todo = set(), [entry]
        while todo:                                  # modules the executable imports
            mod = todo.pop()
            if mod in seen:
                continue
            seen.add(mod)
            todo.extend(_first_party_imports(mod, tree(mod)) - seen)
        params = {}
        for mod in sorted(seen - others):
            names, probs = _declarations_in(mod, tree(mod))
            params.update(names)
            problems.extend(probs)
        if params:
            out[exe] = params
    return out, sorted(set(problems))


# -- docs/nodes.md --------------------------------------------------------------------------
def _strip_code_blocks(text):
    return re.sub(r"^(```|~~~).*?^\1[^\n]*$", "", text, flags=re.S | re.M)


def documented(text):
    """``{section: {name: default_cell}}`` of the ``### Parameters`` tables per ``## section``.

    Also ``{section: set of subsection titles}`` to tell "no table" from "not listed".
    """
    sections, subs, section, in_params = {}, {}, None, False
    for line in _strip_code_blocks(text).splitlines():
        m = re.match(r"^(#{2,6})\s+(.*?)\s*#*\s*$", line)
        if m:
            title = m.group(2).replace("`", "").strip()
            if len(m.group(1)) == 2:
                section, in_params = title, False
                sections.setdefault(section, {})
                subs.setdefault(section, set())
            elif section is not None:
                subs[section].add(title)
                in_params = len(m.group(1)) == 3 and title.lower().startswith("parameters")
            continue
        if not (in_params and line.lstrip().startswith("|")):
            continue
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if set(cells[0]) <= set("-: ") or cells[0].lower().startswith("parameter"):
            continue                                 # separator or header row
        names = re.findall(r"`([A-Za-z_][\w.]*)`", cells[0])
        for name in names:
            sections[section][name] = cells[1] if len(names) == 1 and len(cells) > 1 else None
    return sections, subs


def literal(value):
    """A declared default as docs/nodes.md writes it: the value as in a parameter file."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return value if value else '""'
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(literal(v) for v in value) + "]"
    return repr(value)


def parameter_doc_problems(declared, text, doc="docs/nodes.md"):
    """Every mismatch between declarations and the docs, one line each."""
    sections, subs = documented(text)
    problems = []
    for exe in sorted(set(console_scripts()) | set(declared)):
        if exe not in sections:
            problems.append(f"{doc}: no section '## {exe}' for the executable {exe}")
            continue
        params = declared.get(exe, {})
        if params and not any(s.lower().startswith("parameters") for s in subs[exe]):
            problems.append(f"{doc}: section '## {exe}' has no '### Parameters' table")
        docs = sections[exe]
        for name, (default, desc, where) in sorted(params.items()):
            if name not in docs:
                problems.append(
                    f"{doc}: parameter `{name}` of {exe} (declared in {where}) is missing from "
                    f"'## {exe}' > '### Parameters'; add the row: | `{name}` | "
                    f"`{literal(default)}` | {desc} |")
            else:
                cell = docs[name]
                m = re.fullmatch(r"`([^`]*)`", cell or "")
                if m and m.group(1) != literal(default):
                    problems.append(
                        f"{doc}: '## {exe}' documents `{name}` with default `{m.group(1)}`; "
                        f"declared default (in {where}): `{literal(default)}`")
        for name in sorted(set(docs) - set(params)):
            problems.append(f"{doc}: '## {exe}' > '### Parameters' documents `{name}`, which "
                            f"{exe} does not declare (a renamed or removed parameter?)")
    return problems


def test_every_declared_parameter_is_documented_and_nothing_else():
    declared, problems = declared_parameters()
    text = open(NODES_MD, encoding="utf-8").read()
    problems += parameter_doc_problems(declared, text)
    assert not problems, "\n" + "\n".join(problems)
    # the scan sees the nodes: each has its parameter table (guards against a scan finding
    # nothing and so passing vacuously)
    assert {"sim_bridge", "feature_node", "homography_node", "controller_node", "recorder",
            "teach_reference"} <= set(declared)
    assert sum(len(p) for p in declared.values()) >= 60


def test_the_parameter_check_names_what_is_missing_where():
    """Teeth: a row removed, a row invented and a wrong default are each reported."""
    declared, _ = declared_parameters()
    text = open(NODES_MD, encoding="utf-8").read()
    base = set(parameter_doc_problems(declared, text))   # empty unless the test above fails
    row = re.search(r"^\|\s*`initial_pose`.*\n", text, flags=re.M)
    assert row, "docs/nodes.md lost the sim_bridge initial_pose row this test edits"
    removed = set(parameter_doc_problems(declared, text.replace(row.group(0), ""))) - base
    assert len(removed) == 1, removed
    removed = removed.pop()
    assert removed.startswith("docs/nodes.md: parameter `initial_pose` of sim_bridge (declared "
                              "in sim_bridge/node.py PARAMETERS) is missing from "
                              "'## sim_bridge' > '### Parameters'; add the row: "
                              "| `initial_pose` | `\"\"` | "), removed
    invented = text.replace(row.group(0), row.group(0) + "| `initial_posture` | `x` | |\n")
    assert set(parameter_doc_problems(declared, invented)) - base == {
        "docs/nodes.md: '## sim_bridge' > '### Parameters' documents `initial_posture`, which "
        "sim_bridge does not declare (a renamed or removed parameter?)"}
    wrong = re.sub(r"(\|\s*`mode`\s*\|\s*)`lockstep`", r"\1`realtime`", text)
    assert wrong != text
    assert set(parameter_doc_problems(declared, wrong)) - base == {
        "docs/nodes.md: '## sim_bridge' documents `mode` with default `realtime`; declared "
        "default (in sim_bridge/node.py PARAMETERS): `lockstep`"}


def test_every_parameter_is_declared_through_a_readable_table():
    """No declaration the docs test cannot see (non-literal names, computed tables)."""
    _, problems = declared_parameters()
    assert not problems, "\n".join(problems)


def test_the_declaration_scan_reads_every_form_and_refuses_what_it_cannot_read():
    """Teeth: direct declare_parameter, computed tables and unreadable ones."""
    mod = "clhbvs_ros.nodes.feature_node"             # a real module: its PARAMETERS resolve
    code = ("def f(self, name, table):\n"
            "    self.declare_parameter('direct_one', 2.5)\n"
            "    declare(self, {**PARAMETERS, 'extra_one': (1, 'x')})\n"
            "    self.declare_parameter(name, 1)\n"
            "    declare(self, table)\n")
    names, problems = _declarations_in(mod, ast.parse(code))
    assert names["direct_one"][0] == 2.5 and names["extra_one"][0] == 1
    assert "tag_family" in names                      # from PARAMETERS
    assert len(problems) == 2, problems
    assert "declare_parameter(...) whose name is not a string literal" in problems[0]
    assert "declare(..., table): not a dict computable" in problems[1]


# -- links ----------------------------------------------------------------------------------
def slug(title):
    """GitHub's anchor of a heading: lower case, punctuation dropped, spaces to hyphens."""
    title = re.sub(r"<[^>]+>", "", title)                  # inline HTML
    title = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", title)  # links keep their text
    title = title.strip().lower()
    title = re.sub(r"[^\w\- ]", "", title)
    return title.replace(" ", "-")


def anchors(text):
    """Every anchor of a Markdown file (ATX and setext headings; duplicates get -1, -2...)."""
    out, count = set(), {}
    lines = _strip_code_blocks(text).splitlines()
    titles = []
    for i, line in enumerate(lines):
        m = re.match(r"^#{1,6}\s+(.*?)\s*#*\s*$", line)
        if m:
            titles.append(m.group(1))
        elif i and re.fullmatch(r"(=+|-+)\s*", line) and lines[i - 1].strip() \
                and not lines[i - 1].lstrip().startswith("|"):
            titles.append(lines[i - 1].strip())
    for title in titles:
        s = slug(title)
        n = count.get(s, 0)
        out.add(s if n == 0 else f"{s}-{n}")
        count[s] = n + 1
    out.update(re.findall(r"<a\s+(?:name|id)=\"([^\"]+)\"", text))
    return out


def links(text):
    """Link targets of a Markdown file, outside code blocks and inline code."""
    text = _strip_code_blocks(text)
    text = re.sub(r"`[^`\n]*`", "", text)
    found = re.findall(r"!?\[[^\]]*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)", text)
    found += re.findall(r"^\s*\[[^\]]+\]:\s*(\S+)", text, flags=re.M)
    found += re.findall(r"(?:href|src)=\"([^\"]+)\"", text)
    return found


def link_problems(path, text=None):
    """Every relative link of ``path`` that does not resolve, one line each."""
    text = open(path, encoding="utf-8").read() if text is None else text
    rel = os.path.relpath(path, ROOT)
    problems = []
    for target in links(text):
        if re.match(r"^[a-z][a-z0-9+.-]*:", target, flags=re.I):   # http:, mailto:, ...
            continue
        file_part, _, anchor = target.partition("#")
        dest = os.path.normpath(os.path.join(os.path.dirname(path), file_part)) \
            if file_part else path
        if not os.path.realpath(dest).startswith(os.path.realpath(ROOT) + os.sep):
            problems.append(f"{rel}: link {target} leaves the repository")
        elif not os.path.exists(dest) and os.path.relpath(dest, ROOT) in PENDING_PAGES:
            continue
        elif not os.path.exists(dest):
            problems.append(f"{rel}: link {target}: {os.path.relpath(dest, ROOT)} does not exist")
        elif anchor:
            if not dest.endswith(".md"):
                problems.append(f"{rel}: link {target}: anchor into a file that is not Markdown")
            else:
                with open(dest, encoding="utf-8") as f:
                    target_text = text if dest == path else f.read()
                    if anchor not in anchors(target_text):
                        problems.append(f"{rel}: link {target}: no heading with anchor #{anchor}"
                                        f" in {os.path.relpath(dest, ROOT)}")
    return problems


def doc_files():
    """README.md, CHANGELOG.md and every docs/*.md."""
    files = [os.path.join(ROOT, "README.md"), os.path.join(ROOT, "CHANGELOG.md")]
    return files + sorted(glob.glob(os.path.join(ROOT, "docs", "**", "*.md"), recursive=True))


def test_every_relative_link_and_anchor_resolves():
    files = doc_files()
    assert len(files) >= 8, files
    problems = [p for f in files for p in link_problems(f)]
    assert not problems, "\n" + "\n".join(problems)
    assert sum(len(links(open(f, encoding="utf-8").read())) for f in files) >= 30


def test_the_link_checker_reports_broken_files_and_anchors():
    """Teeth: a missing file, a missing anchor and a link out of the repository are found."""
    doc = os.path.join(ROOT, "docs", "nodes.md")
    text = ("# T\n## Second heading, with `code`\n[ok](#second-heading-with-code) "
            "[ok2](../README.md) [bad](nope.md) [bad anchor](#nowhere) "
            "[bad2](../README.md#no-such-heading) [out](../../etc/passwd) "
            "[web](https://example.com/x.md) `[code](ignored.md)`\n"
            "```\n[block](ignored.md)\n```\n<img src=\"../resource/none.png\">\n")
    got = link_problems(doc, text)
    assert got == [
        "docs/nodes.md: link nope.md: docs/nope.md does not exist",
        "docs/nodes.md: link #nowhere: no heading with anchor #nowhere in docs/nodes.md",
        "docs/nodes.md: link ../README.md#no-such-heading: no heading with anchor "
        "#no-such-heading in README.md",
        "docs/nodes.md: link ../../etc/passwd leaves the repository",
        "docs/nodes.md: link ../resource/none.png: resource/none.png does not exist",
    ], got
    assert slug("Results through ROS 2: the demo") == "results-through-ros-2-the-demo"
    assert slug("a) ROS 2 Jazzy from apt (Ubuntu 24.04)") == "a-ros-2-jazzy-from-apt-ubuntu-2404"


def test_the_readme_is_short_and_starts_with_the_two_commands():
    """README.md <= 8,000 characters, lines <= 99; its first screen has the two commands."""
    text = open(os.path.join(ROOT, "README.md"), encoding="utf-8").read()
    assert len(text) <= 8000, (f"README.md has {len(text)} characters (limit 8,000): move "
                               "reference material into docs/")
    long = [i for i, line in enumerate(text.splitlines(), 1) if len(line) > 99]
    assert not long, f"README.md lines over 99 characters: {long}"
    first_screen = text.split("\n## ", 1)[0]
    for command in ("bash scripts/demo_sim.sh", "bash scripts/test.sh"):
        assert command in first_screen, f"README.md's first screen lacks `{command}`"
    for script in ("scripts/demo_sim.sh", "scripts/test.sh"):
        assert os.path.isfile(os.path.join(ROOT, script)), script


# -- wording: the product speaks of itself, not of its development ---------------------------
#: (pattern, why) of development-log wording. A user cannot see the project's issue tracker
#: or its history: a test docstring says what it checks, a figure states its command and
#: machine, not how it changed or how loaded the machine was.
DEVLOG_PATTERNS = [
    (r"\bissues? ?#?\d+\b|\bthe (?:core )?issue(?:'s)?\b", "an issue of the tracker"),
    (r"(?<![\w&/])#\d+(?:\.\d+)?(?!\w)", "an issue or item number (#NN)"),
    (r"\bitems? \d+\b", "an item number"),
    (r"\(was\b", "what a figure or behaviour was before"),
    (r"\bused to \w[^.\n]{0,60}\bnow\b", "how the code changed"),
    (r"before the changes below|main's controller|\bthe current main\b", "a development state"),
    (r"load average (?:of |at |about |~)*\d", "a load average inside a figure"),
    (r"shared with other jobs", "the machine's load inside a figure"),
    (r"no ROS apt repository on its machines|absent local index folders",
     "the project's own machines"),
]
WORDING_ROOTS = ("clhbvs_ros", "sim_bridge", "test", "docs", "scripts", "config", "bench/visp",
                 "README.md", "CHANGELOG.md", "package.xml", "setup.py")


def devlog_problems(rel, text):
    """Every development-log phrase of one file, ``path:line: 'match' (why)``."""
    problems = []
    for lineno, line in enumerate(text.splitlines(), 1):
        line = re.sub(r"https?://\S+", "", line)        # links to upstream trackers are fine
        for pattern, why in DEVLOG_PATTERNS:
            for m in re.finditer(pattern, line, flags=re.I):
                problems.append(f"{rel}:{lineno}: '{m.group(0)}' ({why})")
    return problems


def wording_files():
    """Text files of WORDING_ROOTS (source, scripts, docs), this test file excepted."""
    out = []
    for root in WORDING_ROOTS:
        path = os.path.join(ROOT, root)
        paths = [path] if os.path.isfile(path) else \
            [os.path.join(d, f) for d, _, fs in os.walk(path) for f in fs]
        out += [p for p in paths if p.endswith((".py", ".md", ".sh", ".txt", ".yaml", ".xml",
                                                ".cpp"))
                and "__pycache__" not in p and os.path.abspath(p) != os.path.abspath(__file__)]
    return sorted(out)


def test_no_development_log_wording_in_code_tests_or_docs():
    files = wording_files()
    assert len(files) > 100, len(files)
    problems = [p for f in files
                for p in devlog_problems(os.path.relpath(f, ROOT),
                                         open(f, encoding="utf-8").read())]
    assert not problems, "\n" + "\n".join(problems)


def test_the_wording_check_finds_each_kind_and_spares_links_and_colours():
    text = ("Fixed in issue #15 and issue 8 (the issue's goal).\n"
            "\"\"\"#17.1: frozen.\"\"\"\n# item 12: x\n"
            "0.2 px (was: 0.4 px)\nThe first copy used to win; now a hold.\n"
            "2 cores, load average 4.2\ncolor='#1f77b4', see "
            "https://github.com/opencv/opencv-python/issues/1211 and docs#anchor-2\n")
    got = devlog_problems("x.md", text)
    assert [p.split(": ", 1)[0] for p in got] == [
        "x.md:1", "x.md:1", "x.md:1", "x.md:1", "x.md:2", "x.md:3", "x.md:4", "x.md:5",
        "x.md:6"], got


# -- README: results table, options ---------------------------------------------------------
NUMBER = re.compile(r"(?<![\w.])\d+(?:\.\d+)?(?:e[-+]?\d+)?(?![\w.]*\d)", flags=re.I)


def numbers(text):
    """The numeric values written in a text (1.63e-03 and 0.00163 are the same value)."""
    return {float(m.group(0)) for m in NUMBER.finditer(text)}


def results_rows(text):
    """(row text, [link targets]) of the table under README's ``## Results``."""
    section = text.split("\n## Results", 1)[1].split("\n## ", 1)[0]
    refs = dict(re.findall(r"^\[([^\]]+)\]:\s*(\S+)", section, flags=re.M))
    rows = []
    for line in section.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")] \
            if line.startswith("|") else []
        if len(cells) < 3 or set(cells[0]) <= set("-: ") or cells[0] == "result":
            continue
        targets = [refs.get(r, r) for r in re.findall(r"\]\[([^\]]+)\]", line)]
        targets += re.findall(r"\]\(([^)\s]+)\)", line)
        rows.append((" | ".join(cells[:2]), targets))
    return rows


def results_problems(readme):
    """Every README results row whose numbers its linked docs page does not state."""
    problems = []
    rows = results_rows(readme)
    if not 1 <= len(rows) <= 8:
        problems.append(f"README.md: the results table has {len(rows)} rows (1 to 8)")
    for row, targets in rows:
        pages = [t.split("#")[0] for t in targets if t.startswith("docs/")]
        if not pages:
            problems.append(f"README.md: results row '{row}' links to no page in docs/")
            continue
        stated = set().union(*(numbers(open(os.path.join(ROOT, p), encoding="utf-8").read())
                               for p in pages))
        for value in sorted(numbers(row) - stated):
            problems.append(f"README.md: results row '{row}': {value:g} is not on "
                            f"{', '.join(pages)}")
    return problems


def test_every_number_of_the_readme_results_is_on_its_docs_page():
    readme = open(os.path.join(ROOT, "README.md"), encoding="utf-8").read()
    assert len(results_rows(readme)) >= 5
    problems = results_problems(readme)
    assert not problems, "\n" + "\n".join(problems)


def test_the_results_check_finds_a_number_the_docs_do_not_state():
    """Teeth: a changed figure, a row without a docs link and a 1.63e-03 = 0.00163 match."""
    readme = open(os.path.join(ROOT, "README.md"), encoding="utf-8").read()
    assert numbers("p50 1.63e-03 rad, 2.5-D, 24/49 s, fr3") == {0.00163, 2.5, 24.0, 49.0}
    row = next(line for line in readme.splitlines() if "0.415 ms" in line)
    changed = readme.replace(row, row.replace("0.415 ms", "0.405 ms"))
    cells = " | ".join(c.strip() for c in row.strip("|").split("|")[:2])
    assert [p for p in results_problems(changed) if "0.405" in p] == [
        f"README.md: results row '{cells.replace('0.415', '0.405')}': 0.405 is not on "
        "docs/benchmarks.md"]
    unlinked = readme.replace(row, "| a figure | 3 ms | bench/REPORT.md |")
    assert "README.md: results row 'a figure | 3 ms' links to no page in docs/" in \
        results_problems(unlinked)


def test_the_readme_lists_every_option_of_demo_sim():
    script = open(os.path.join(ROOT, "scripts", "demo_sim.sh"), encoding="utf-8").read()
    options = set(re.findall(r"^\s*(--[a-z][a-z-]*)\)", script, flags=re.M))
    assert {"--scenario", "--learning-law", "--realtime"} <= options, options
    readme = open(os.path.join(ROOT, "README.md"), encoding="utf-8").read()
    first_screen = readme.split("\n## ", 1)[0]
    missing = sorted(o for o in options if f"`{o}" not in first_screen)
    assert not missing, f"README.md's options list lacks {missing} (scripts/demo_sim.sh --help)"


# -- docs: reading path, pictures ----------------------------------------------------------
def next_line(text):
    """The last non-empty line of a page if it starts with "Next:", else None."""
    lines = [line for line in text.strip().splitlines() if line.strip()]
    return lines[-1] if lines and lines[-1].startswith("Next:") else None


def test_every_docs_page_ends_with_where_to_go_next():
    problems = []
    for path in sorted(glob.glob(os.path.join(ROOT, "docs", "*.md"))):
        rel = os.path.relpath(path, ROOT)
        line = next_line(open(path, encoding="utf-8").read())
        if line is None or not links(line):
            problems.append(f"{rel}: the last line is not 'Next: [page](page.md) ...'")
    for page, after in zip(READING_PATH, READING_PATH[1:]):
        path = os.path.join(ROOT, page)
        if not os.path.exists(path) and page in PENDING_PAGES:
            continue
        line = next_line(open(path, encoding="utf-8").read()) or ""
        if os.path.basename(after) not in [t.split("#")[0] for t in links(line)]:
            problems.append(f"{page}: 'Next:' does not link to {after} (the reading path)")
    readme = open(os.path.join(ROOT, "README.md"), encoding="utf-8").read()
    path_in_readme = [t for t in links(readme.split("## Where to go next", 1)[1])
                      if t in READING_PATH]
    if path_in_readme[:len(READING_PATH)] != READING_PATH:
        problems.append(f"README.md: 'Where to go next' lists {path_in_readme}, "
                        f"not the reading path {READING_PATH}")
    assert not problems, "\n" + "\n".join(problems)


def test_pictures_are_shown_and_small():
    """demo.md, scenarios.md, studies.md show figures; every linked PNG is <= 200 KB."""
    problems = []
    for page in ("docs/demo.md", "docs/scenarios.md", "docs/studies.md"):
        text = open(os.path.join(ROOT, page), encoding="utf-8").read()
        if not re.search(r"!\[[^\]]*\]\([^)]+\.png\)", text):
            problems.append(f"{page}: shows no picture")
    for f in doc_files():
        for target in links(open(f, encoding="utf-8").read()):
            png = os.path.normpath(os.path.join(os.path.dirname(f), target))
            if target.endswith(".png") and os.path.isfile(png) and \
                    os.path.getsize(png) > 200_000:
                problems.append(f"{os.path.relpath(f, ROOT)}: {target} has "
                                f"{os.path.getsize(png)} bytes (limit 200 KB)")
    assert not problems, "\n" + "\n".join(problems)
