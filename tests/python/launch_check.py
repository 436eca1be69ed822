#!/usr/bin/env python3
"""Evaluates deploy/launch/phantom.launch.xml as ros2 launch would, for each `mode`.

No launch wheels exist on PyPI, so this implements the XML frontend's part that the file uses:
<arg> defaults and command-line overrides, $(var ...), $(find-pkg-share ...) through
ament_index_python (AMENT_PREFIX_PATH), <node pkg exec name if>, <param from>, <remap>.
Anything else in the file (another tag, attribute or substitution) is an error, so the test
notices when the file outgrows this checker. Prints JSON: {mode: [node, ...]}.
argv: LAUNCH_FILE MODE...
"""
import json
import re
import sys
import xml.etree.ElementTree as ET

from ament_index_python.packages import get_package_share_directory

SUBST = re.compile(r'\$\(([a-z-]+) ([^)]*)\)')
KNOWN = {
    'arg': {'name', 'default', 'description'},
    'node': {'pkg', 'exec', 'name', 'output', 'respawn', 'respawn_delay', 'if'},
    'param': {'from'},
    'remap': {'from', 'to'},
}


def evaluate(text, args):
    def sub(m):
        kind, value = m.group(1), m.group(2)
        if kind == 'var':
            if value not in args:
                raise SystemExit(f'$(var {value}) before its <arg>')
            return args[value]
        if kind == 'find-pkg-share':
            return get_package_share_directory(value)
        raise SystemExit(f'unsupported substitution $({kind} ...)')
    return SUBST.sub(sub, text)


def truthy(text):
    if text.lower() in ('true', '1'):
        return True
    if text.lower() in ('false', '0'):
        return False
    raise SystemExit(f'`if` value {text!r} is not a boolean')


def load(path, overrides):
    root = ET.parse(path).getroot()
    if root.tag != 'launch':
        raise SystemExit(f'root element is <{root.tag}>, not <launch>')
    args, nodes = {}, []
    for el in root:
        unknown = set(el.attrib) - KNOWN.get(el.tag, set())
        if el.tag not in KNOWN or unknown:
            raise SystemExit(f'unsupported <{el.tag}> or attributes {unknown}')
        if el.tag == 'arg':
            name = el.attrib['name']
            args[name] = overrides.get(name, evaluate(el.attrib.get('default', ''), args))
        elif el.tag == 'node':
            a = {k: evaluate(v, args) for k, v in el.attrib.items()}
            if 'if' in a and not truthy(a['if']):
                continue
            node = {'pkg': a['pkg'], 'exec': a['exec'], 'name': a.get('name'),
                    'respawn': a.get('respawn'), 'params_files': [], 'remaps': {}}
            for child in el:
                unknown = set(child.attrib) - KNOWN.get(child.tag, set())
                if child.tag not in ('param', 'remap') or unknown:
                    raise SystemExit(f'unsupported <{child.tag}> in <node> or attributes {unknown}')
                c = {k: evaluate(v, args) for k, v in child.attrib.items()}
                if child.tag == 'param':
                    node['params_files'].append(c['from'])
                else:
                    node['remaps'][c['from']] = c['to']
            nodes.append(node)
    return nodes


def main():
    path, modes = sys.argv[1], sys.argv[2:]
    out = {m: load(path, {'mode': m}) for m in modes}
    out['no_record'] = load(path, {'record': 'false', 'lidar_topic': '/livox/points'})
    print(json.dumps(out))


if __name__ == '__main__':
    main()
