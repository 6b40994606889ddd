"""`settings-table`: every key of the run's settings, from the code's one home for them (the parts' sections, as
`drq-pref-train --help-settings` prints them), so the page can never disagree with the code."""
from docutils import nodes
from sphinx.util.docutils import SphinxDirective


class SettingsTable(SphinxDirective):
    def run(self) -> list[nodes.Node]:
        from omegaconf import OmegaConf

        from drq_pref.foundations.settings import sections
        from drq_pref.run.settings import Settings, all_keys

        docs = dict(sections(Settings))
        out: list[nodes.Node] = []
        groups: dict[str, list] = {}
        for key in all_keys().values():
            groups.setdefault(key.name.rpartition(".")[0], []).append(key)
        for head, keys in groups.items():
            section = nodes.section(ids=[f"settings-{head or 'top'}".replace(".", "-")])
            section += nodes.title(text=f"{head} — {docs[head]}" if head else "top-level keys")
            table = nodes.table()
            group = nodes.tgroup(cols=4)
            table += group
            for width in (22, 14, 24, 40):
                group += nodes.colspec(colwidth=width)
            head_row = nodes.row()
            for label in ("key", "default", "type and range", "meaning"):
                head_row += nodes.entry("", nodes.paragraph(text=label))
            group += nodes.thead("", head_row)
            body = nodes.tbody()
            for key in keys:
                kind = [a for a in getattr(key.type, "__args__", ()) if a is not type(None)] or [key.type]
                name = getattr(kind[0], "__name__", str(kind[0]).replace("typing.", ""))
                default = "set by the task" if key.default == "???" else \
                    OmegaConf.to_yaml({"v": key.default})[3:].strip()
                allowed = key.check.says if key.check is not None else f"any: {key.any_value}"
                row = nodes.row()
                for text, literal in ((key.name, True), (default, True), (f"{name}; {allowed}", False),
                                      (key.doc, False)):
                    cell = nodes.literal(text=text) if literal else nodes.Text(text)
                    row += nodes.entry("", nodes.paragraph("", "", cell))
                body += row
            group += body
            section += table
            out.append(section)
        return out


def setup(app):
    app.add_directive("settings-table", SettingsTable)
    return {"parallel_read_safe": True, "parallel_write_safe": True}
