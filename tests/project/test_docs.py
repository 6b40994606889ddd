"""The documentation site builds strictly and works in a real browser: every page loads without a console error or
a missing image, the navigation reaches every page, the search finds a setting; what the pages name stays true
(every `key=value` setting exists)."""
import functools
import html
import http.server
import re
import shutil
import subprocess
import threading
import urllib.parse
from pathlib import Path

import forked_cli
from page_blocks import QUICK

MARKS = (QUICK, "<!-- run by ", "<!-- not run: ")
import pytest
from playwright import sync_api

from drq_pref.human.browser import launch
from drq_pref.run.settings import all_keys

GROUPS = {"task", "method", "preset", "hydra/launcher", "hydra.run.dir", "hydra.sweep.dir", "hydra.sweep.subdir",
          "hydra.job.num"}  # what a command line sets besides the settings


@pytest.fixture(scope="module")
def site(root, tmp_path_factory):
    out = tmp_path_factory.mktemp("site")
    done = subprocess.run([str(root / "scripts" / "build_docs.sh"), str(out)], capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    return out


@pytest.fixture(scope="module")
def served(site):
    handler = functools.partial(http.server.SimpleHTTPRequestHandler, directory=str(site))
    handler.log_message = lambda *args: None
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    yield f"http://127.0.0.1:{server.server_address[1]}/"
    server.shutdown()


def pages(site: Path) -> set[str]:
    return {p.relative_to(site).as_posix() for p in site.rglob("*.html")
            if not p.relative_to(site).as_posix().startswith(("_", "search.html", "genindex.html", "py-modindex"))}


def test_a_broken_link_fails_the_strict_build(root, tmp_path):
    """The site's own configuration and strict flags, on two pages of which one links to a missing page."""
    docs = tmp_path / "docs"
    docs.mkdir()
    (docs / "conf.py").write_text((root / "docs" / "conf.py").read_text().replace("DOCS.parent", f"Path({str(root)!r})")
                                  .replace('str(DOCS / "_ext")', repr(str(root / "docs" / "_ext"))))
    shutil.copytree(root / "docs" / "_static", docs / "_static")
    (docs / "index.md").write_text("# Home\n\n```{toctree}\ntasks\n```\n")
    (docs / "tasks.md").write_text("# Tasks\n\nSee [the missing page](no-such-page.md).\n")
    done = subprocess.run([str(root / ".venv" / "bin" / "python"), "-m", "sphinx", "-W", "--keep-going", "-n", "-q",
                           "-b", "html", str(docs), str(tmp_path / "out")], capture_output=True, text=True, timeout=300)
    assert done.returncode != 0 and "no-such-page" in done.stderr
    (docs / "tasks.md").write_text("# Tasks\n\nSee [home](index.md).\n")  # and the same pages, mended, build
    done = subprocess.run([str(root / ".venv" / "bin" / "python"), "-m", "sphinx", "-W", "--keep-going", "-n", "-q",
                           "-b", "html", str(docs), str(tmp_path / "out2")], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]


def test_every_page_loads_whole_and_the_navigation_reaches_it(site, served):
    """Every page is reached from the home page, loads without an error or a missing file, and at 1280 px no
    code block or table is wider than its column."""
    expected = pages(site)
    assert {"index.html", "settings.html", "methods/policer.html", "api.html", "troubleshooting.html"} <= expected
    reached, queue, problems = set(), ["index.html"], []
    with sync_api.sync_playwright() as pw:
        browser = launch(pw)
        page = browser.new_page(viewport={"width": 1280, "height": 900})
        page.on("console", lambda m: problems.append(f"{page.url}: {m.text}")
                if m.type == "error" and not m.text.startswith("Failed to load resource") else None)
        page.on("response", lambda r: problems.append(f"{r.url}: {r.status}")  # a page's missing file, named
                if r.status >= 400 and not r.url.endswith("favicon.ico") else None)
        page.on("pageerror", lambda e: problems.append(f"{page.url}: {e}"))
        while queue:
            name = queue.pop()
            if name in reached:
                continue
            reached.add(name)
            page.goto(served + name)
            page.wait_for_load_state("load")
            broken = page.evaluate("[...document.images].filter(i => !i.complete || i.naturalWidth === 0)"
                                   ".map(i => i.src)")
            assert not broken, f"{name}: images that did not load: {broken}"
            wide = page.evaluate("[...document.querySelectorAll('article pre, article table')]"
                                 ".filter(e => e.scrollWidth > e.parentElement.clientWidth + 1 || "
                                 "e.getBoundingClientRect().right > document.querySelector('article')"
                                 ".getBoundingClientRect().right + 8).map(e => e.tagName + ': ' + "
                                 "e.textContent.slice(0, 60))")
            assert not wide, f"{name} at 1280 px: wider than the column: {wide}"
            for href in page.eval_on_selector_all("a[href]", "as => as.map(a => a.href)"):
                local = urllib.parse.urldefrag(href)[0].removeprefix(served)
                if local.endswith(".html") and not local.startswith(("http", "_")) and local in expected:
                    queue.append(local)
        browser.close()
    assert not problems, problems
    assert reached == expected, sorted(expected - reached)


def test_the_search_finds_a_setting(served):
    with sync_api.sync_playwright() as pw:
        browser = launch(pw)
        page = browser.new_page()
        page.goto(served + "search.html?q=cer.scope")
        page.wait_for_selector("#search-results li a", timeout=30000)
        hits = page.eval_on_selector_all("#search-results li a", "as => as.map(a => a.href)")
        browser.close()
    assert any("settings.html" in hit for hit in hits), hits


def test_every_setting_a_page_names_exists(root):
    """Each `key=value` in a page's inline code or shell blocks: Python's keyword arguments (`trust_code=True`) and
    the fidelity table's quotes of the official code's own keys are not settings."""
    keys = set(all_keys())
    named = set()
    for path in [root / "README.md", *sorted((root / "docs").rglob("*.md"))]:
        if "results" in path.parts or path.name == "fidelity.md":
            continue
        text = re.sub(r"```python\n.*?```", "", path.read_text(), flags=re.S)
        for key, value in re.findall(r"`(?:drq-pref-train [^`]*?)?\b([a-z_]+(?:\.[a-z_]+)*)=([^`\s]*)", text):
            if value and not re.match(r"(True|False|None|\{|\d+\*\*)", value):
                named.add((path.name, key))
    unknown = sorted((page, key) for page, key in named
                     if key not in keys and key not in GROUPS and not key.startswith("env_kwargs"))
    assert len(named) > 30 and not unknown, unknown


@pytest.mark.parametrize("command", ["drq-pref-train", "drq-pref-eval", "drq-pref-label", "drq-pref-reward", "drq-pref-report",
                                     "drq-pref-wallclock"])
def test_a_commands_page_shows_its_help_as_the_command_prints_it(root, site, command):
    import html
    import os

    done = forked_cli.run([str(root / ".venv" / "bin" / command), "--help"], capture_output=True, text=True,
                          timeout=120, env={**os.environ, "COLUMNS": "100"})
    assert done.returncode == 0 and done.stdout.startswith(f"usage: {command}"), done.stderr
    page = html.unescape(re.sub(r"<[^>]+>", "", (site / "commands.html").read_text()))
    assert done.stdout.strip() in page


def test_every_code_block_runs_in_the_tests_or_says_why_not(root):
    """A shell block follows a comment the site does not show, `<!-- quick: ... -->` (run as printed),
    `<!-- run by ... -->` or `<!-- not run: why -->`, never a line inside the block that a reader would copy; a
    Python block lies on a page
    whose blocks the tests run (test_page_examples.py, and the dataset page's in test_dataset.py)."""
    run_pages = {"own-task.md", "own-part.md", "api.md", "dataset.md"}
    pages = [root / "README.md", *sorted((root / "docs").rglob("*.md"))]
    python_pages, unmarked = set(), []
    for path in pages:
        if "results" in path.parts:
            continue
        for language, first, before in fenced_blocks(path.read_text()):
            if language == "python":
                python_pages.add(path.name)
            elif language in ("bash", "sh", "shell", "console") and not before.startswith(MARKS):
                unmarked.append(f"{path.name}: {first}")
    assert python_pages <= run_pages, python_pages - run_pages
    assert not unmarked, unmarked


def fenced_blocks(text):
    """(language, first line, the line before) of each fenced block; a block without a language is a picture or
    output."""
    blocks, lines, i = [], text.splitlines(), 0
    while i < len(lines):
        if lines[i].startswith("```"):
            language = lines[i][3:].strip().strip("{}")
            blocks.append((language, lines[i + 1] if i + 1 < len(lines) else "", lines[i - 1] if i else ""))
            i += 1
            while i < len(lines) and not lines[i].startswith("```"):
                i += 1
        i += 1
    return blocks


def test_every_one_line_error_the_code_raises_is_explained_on_the_troubleshooting_page(root, site):
    """Each module that raises a one-line error is claimed by one section of the page (the build warns otherwise);
    the lines read from the source are all there is (a textual count agrees) and are all on the built page."""
    import importlib.util
    spec = importlib.util.spec_from_file_location("error_lines", root / "docs" / "_ext" / "error_lines.py")
    error_lines = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(error_lines)
    found = error_lines.lines()
    raised = sum(len(re.findall(r"raise (?:DrqPrefError|Rejected|StoreRefused)\(", p.read_text()))
                 for p in (root / "drq_pref").rglob("*.py"))
    assert len(found) >= raised > 200
    assert not [line for line in found if line.message.startswith("(built at run time")]
    page = (root / "docs" / "troubleshooting.md").read_text()
    claims = [m for block in re.findall(r"```\{error-lines\}\n(.*?)```", page, re.S) for m in block.split()]
    assert len(claims) == len(set(claims)) and set(claims) == {line.module for line in found}
    built = " ".join(html.unescape(re.sub(r"<[^>]+>", " ", (site / "troubleshooting.html").read_text())).split())
    missing = [line for line in found
               if " ".join(max(line.message.split("…"), key=len).split()) not in built]
    assert not missing
    assert "already holds a run: pass resume=true to continue it" in built


# what a page may run that this machine need not have: a cluster's, a container's, a GPU's, a remote shell's
ELSEWHERE = {"sbatch", "squeue", "scancel", "srun", "docker", "nvidia-smi", "ssh", "apptainer", "singularity"}
SHELL = {"cd", "source", "export", "for", "do", "done", "then", "fi", "if", "echo", "mkdir", "cat", "ls", "kill",
         "wait", "tail", "git", "pip", "python3", "apt-get", "curl", "tar", "time", "nohup"}


def shell_commands(text):
    """(first word, line) of each command in the page's shell blocks: continuations joined, comments and
    environment assignments (`MUJOCO_GL=egl cmd`) left out, each part of `a && b` or `a | b` its own."""
    for block in re.findall(r"```(?:bash|sh|shell)\n(.*?)```", text, re.S):
        for line in block.replace("\\\n", " ").splitlines():
            line = line.split(" #", 1)[0].strip()
            if not line or line.startswith("#"):
                continue
            for part in re.split(r"&&|\|\||;|\|", line):
                words = [w for w in part.split() if not re.fullmatch(r"[A-Z_][A-Z0-9_]*=\S*", w)]
                if words:
                    yield words[0], line


def test_every_command_a_page_shows_runs_as_typed_in_the_active_environment(root):
    """With the environment active (its bin on the PATH, as the pages say), each command a shell block names is
    there: the package's commands, the repository's scripts, the system's tools."""
    import os
    import shutil
    import sys

    path = f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}"
    missing = []
    for page in [root / "README.md", *sorted((root / "docs").rglob("*.md"))]:
        if "results" in page.parts:
            continue
        for word, line in shell_commands(page.read_text()):
            if word in ELSEWHERE | SHELL or (root / word).exists() or shutil.which(word, path=path):
                continue
            missing.append(f"{page.name}: {word} ({line[:80]})")
    assert not missing, missing


WORKSHOP = (r"\blent\b", r"\$OUT\b", r"\btimeout_s\b", "# run by", "# not run by the tests", r"\.\./shared/")


def test_the_site_speaks_to_users_not_of_the_workshop(root, site):
    """No page of the site or the README names the machines the project is built on, their limits, the tests'
    markers or files a user does not have."""
    import html

    found = []
    for page in [*sorted(site.rglob("*.html")), root / "README.md"]:
        if "_sources" in page.parts or "_static" in page.parts:
            continue
        text = html.unescape(re.sub(r"<[^>]+>", "", page.read_text()))
        found += [f"{page.name}: {word}" for word in WORKSHOP if re.search(word, text)]
    assert not found, found


def test_each_method_page_shows_the_results_its_records_hold(root):
    """The method pages' tables are drawn from the committed records: a new record, or a hand edit of a table,
    that the script has not redrawn fails here."""
    import sys

    done = subprocess.run([sys.executable, str(root / "scripts" / "make_method_results.py"), "--check"],
                          capture_output=True, text=True)
    assert done.returncode == 0, done.stdout + done.stderr
    for method in ("drqv2", "pebble", "surf", "qpa", "policer"):
        page = (root / "docs" / "methods" / f"{method}.md").read_text()
        assert f"../results/methods/{method}.md" in page
        assert (root / "docs" / "results" / "methods" / f"{method}.png").exists()


def test_the_learning_step_on_the_first_run_page_is_the_one_its_figure_was_made_with(root):
    """The page's command and the script that trains it and draws its figure cannot drift apart."""
    import ast
    import shlex

    page = (root / "docs" / "first-run.md").read_text()
    block = page.split("scripts/check_first_run_step.py trains it", 1)[1].split("```bash\n", 1)[1].split("```", 1)[0]
    typed = shlex.split(block.replace("\\\n", " "))
    tree = ast.parse((root / "scripts" / "check_first_run_step.py").read_text())
    names = {t.id: node.value for node in tree.body if isinstance(node, ast.Assign) for t in node.targets
             if isinstance(t, ast.Name)}
    frames = ast.literal_eval(names["FRAMES"])
    step = [ast.literal_eval(e) if isinstance(e, ast.Constant) else f"num_train_frames={frames}"
            for e in names["STEP"].elts]
    assert typed[0] == "drq-pref-train" and [a for a in typed[1:] if not a.startswith("run_dir=")] == step
