#!/usr/bin/env python3
"""Fails when a function in engine/, server/ or client/ is longer than 80 lines (issue 16's rule:
small functions with their inputs and outputs in the signature). Brace matching on the tracked
sources with comments and string literals blanked out; descends into namespaces, classes and
structs; a lambda counts as part of its function. Usage: scripts/check-function-length.py [N]"""
import os
import re
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
LIMIT = int(sys.argv[1]) if len(sys.argv) > 1 else 80


def blank(text):
    """Comments and string/char literals replaced by spaces (newlines kept)."""
    out, i, n = [], 0, len(text)
    while i < n:
        if text.startswith('//', i):
            j = text.find('\n', i)
            j = n if j < 0 else j
            out.append(' ' * (j - i))
            i = j
        elif text.startswith('/*', i):
            j = text.find('*/', i) + 2
            out.append(re.sub(r'[^\n]', ' ', text[i:j]))
            i = j
        elif text.startswith('R"', i) and (i == 0 or not text[i - 1].isalnum()):
            m = re.match(r'R"([^(]*)\(', text[i:])
            end = ')' + m.group(1) + '"'
            j = text.find(end, i) + len(end)
            out.append(re.sub(r'[^\n]', ' ', text[i:j]))
            i = j
        elif text[i] in '"\'' and not (text[i] == "'" and i > 0 and text[i - 1].isalnum()):
            q, j = text[i], i + 1
            while text[j] != q:
                j += 2 if text[j] == '\\' else 1
            out.append(q + ' ' * (j - i - 1) + q)
            i = j + 1
        else:
            out.append(text[i])
            i += 1
    return ''.join(out)


def functions(text):
    """(first line, line count, header) of every function body."""
    found = []

    def scan(a, b):
        i, start = a, a
        while i < b:
            c = text[i]
            if c in ';}':
                start = i + 1
            elif c == '{':
                depth, j = 1, i + 1
                while depth:
                    depth += {'{': 1, '}': -1}.get(text[j], 0)
                    j += 1
                header = re.sub(r'\s+', ' ', text[start:i]).strip()
                scope = header.split('(')[0]
                if re.search(r'\b(namespace|class|struct|union)\b', scope):
                    scan(i + 1, j - 1)
                elif (header and '(' in header and not header.endswith('=') and
                      not re.match(r'^(if|for|while|switch|else|do|enum)\b', header)):
                    lead = len(text[start:i]) - len(text[start:i].lstrip())
                    first = text.count('\n', 0, start + lead) + 1
                    found.append((first, text.count('\n', 0, j) + 2 - first, header))
                i = start = j
                continue
            i += 1

    scan(0, len(text))
    return found


def main():
    files = subprocess.check_output(['git', 'ls-files', 'engine', 'server', 'client'], cwd=ROOT,
                                    text=True).split()
    long = []
    for f in files:
        if f.endswith(('.cc', '.h')):
            text = blank(open(os.path.join(ROOT, f), encoding='utf-8').read())
            long += [(n, f, line, h) for line, n, h in functions(text) if n > LIMIT]
    for n, f, line, header in sorted(long, reverse=True):
        print(f'{f}:{line}: {n} lines: {header[:90]}')
    if long:
        print(f'check-function-length: {len(long)} function(s) over {LIMIT} lines')
        return 1
    print(f'check-function-length: no function over {LIMIT} lines')
    return 0


if __name__ == '__main__':
    sys.exit(main())
