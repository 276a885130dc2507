"""Writing a study's results: its rows as CSV, its table into a doc between markers."""
import csv
import os
import re


def write_rows(path, rows):
    """Writes a list of dicts (the first one's keys as the header) to a CSV file."""
    os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0].keys()))
        w.writeheader()
        w.writerows(rows)


def replace_section(doc, begin, end, block):
    """Replaces the text from `begin` to `end` in the file `doc` with `block` (which holds both
    markers). Returns False, touching nothing, where the file or a marker is missing."""
    if not os.path.exists(doc):
        return False
    with open(doc) as f:
        text = f.read()
    if begin not in text or end not in text:
        return False
    text = re.sub(re.escape(begin) + ".*?" + re.escape(end), lambda m: block, text, flags=re.S)
    with open(doc, "w") as f:
        f.write(text)
    return True


def write_section(doc, begin, end, lines):
    """Closes `lines` (which open with `begin`) with `end` and writes them into `doc` between the
    markers; prints them where `doc` has no such section."""
    block = "\n".join(lines + ["", end])
    if replace_section(doc, begin, end, block):
        print(f"updated {doc}")
    else:
        print(block)
