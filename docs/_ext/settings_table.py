"""`settings-table`: every key of the run's settings, from the code's one home for them (the parts' sections, as
`drq-pref-train --help-settings` prints them), so the page can never disagree with the code."""
from docutils import nodes
from sphinx.util.docutils import SphinxDirective


class SettingsTable(SphinxDirective):
    def run(self) -> list[nodes.Node]:
        from drq_pref.foundations.settings import sections
        from drq_pref.run.settings import Settings
        from drq_pref.run.settings_help import rows

        docs = dict(sections(Settings))
        out: list[nodes.Node] = []
        groups: dict[str, list] = {}
        for row in rows():
            groups.setdefault(row[0].rpartition(".")[0], []).append(row)
        for head, members in groups.items():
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
            for name, default, kind, changed, meaning in members:
                row = nodes.row()
                said = meaning + (f" Changed by {changed}." if changed else "")
                for text, literal in ((name, True), (default, True), (kind, False), (said, False)):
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
