#!/usr/bin/env python3
"""Checks that the DDS contract's descriptions agree (a CTest test, tests/dds/CMakeLists.txt):

1. idl/ros2/qtraj/msg/*.msg describe the same types as idl/qtraj.idl: every struct <Name>_ has a
   <Name>.msg with the same fields in the same order and matching types; every module
   <Name>_Constants has the same constants (type, name, value) in <Name>.msg; no .msg without
   an IDL counterpart.
2. Cyclone's Internal/MaxSampleSize in deploy/cyclonedds-*.xml stays above the payload limits of
   idl/qtraj_dds.hpp, and the protocol version named in the IDL is kProtocolVersion.

  check_contract.py SOURCE_DIR              exit 0 when all agree, 1 with the differences
  check_contract.py --self-test SOURCE_DIR  exit 0 when the check detects planted differences
"""
import copy
import pathlib
import re
import sys

IDL_PRIMITIVES = {
    "boolean": "bool", "octet": "byte", "char": "char", "short": "int16", "unsigned short": "uint16",
    "long": "int32", "unsigned long": "uint32", "long long": "int64", "unsigned long long": "uint64",
    "float": "float32", "double": "float64", "int8": "int8", "uint8": "uint8", "int16": "int16",
    "uint16": "uint16", "int32": "int32", "uint32": "uint32", "int64": "int64", "uint64": "uint64",
}


def strip_idl_comments(text):
    text = re.sub(r"/\*.*?\*/", " ", text, flags=re.S)
    return re.sub(r"//[^\n]*", "", text)


def idl_type_to_ros(t):
    """An IDL member type in the ROS 2 .msg spelling (string<64> -> string<=64, ...)."""
    t = " ".join(t.split())
    m = re.fullmatch(r"sequence\s*<\s*(.+?)\s*(?:,\s*(\d+)\s*)?>", t)
    if m:
        return idl_type_to_ros(m.group(1)) + ("[<=%s]" % m.group(2) if m.group(2) else "[]")
    m = re.fullmatch(r"string\s*(?:<\s*(\d+)\s*>)?", t)
    if m:
        return "string<=%s" % m.group(1) if m.group(1) else "string"
    if t in IDL_PRIMITIVES:
        return IDL_PRIMITIVES[t]
    if t.endswith("_"):  # a type of this contract, e.g. RequestId_
        return t[:-1]
    raise ValueError("IDL type %r has no ROS 2 equivalent" % t)


def parse_idl(text):
    """{"structs": {Name: [(type, name)]}, "constants": {Name: [(type, name, value)]}} with the
    trailing underscore and "_Constants" taken off the names."""
    text = strip_idl_comments(text)
    structs, constants = {}, {}
    for m in re.finditer(r"struct\s+(\w+)\s*\{(.*?)\}\s*;", text, flags=re.S):
        name, body = m.group(1), m.group(2)
        fields = []
        for stmt in body.split(";"):
            stmt = re.sub(r"@\w+(\([^)]*\))?", "", stmt).strip()
            if not stmt:
                continue
            fm = re.fullmatch(r"(.+?)\s+(\w+)", stmt, flags=re.S)
            if not fm:
                raise ValueError("cannot read member %r of %s" % (stmt, name))
            fields.append((idl_type_to_ros(fm.group(1)), fm.group(2)))
        if not name.endswith("_"):
            raise ValueError("struct %s: contract types end with an underscore (ROS 2 mapping)" % name)
        structs[name[:-1]] = fields
    for m in re.finditer(r"module\s+(\w+)_Constants\s*\{(.*?)\}\s*;", text, flags=re.S):
        consts = []
        for cm in re.finditer(r"const\s+(.+?)\s+(\w+)\s*=\s*([^;]+);", m.group(2)):
            consts.append((idl_type_to_ros(cm.group(1)), cm.group(2), cm.group(3).strip()))
        constants[m.group(1)] = consts
    return {"structs": structs, "constants": constants}


def parse_msg(text):
    """(fields [(type, name)], constants [(type, name, value)]) of a .msg file."""
    fields, consts = [], []
    for line in text.splitlines():
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        m = re.fullmatch(r"(\S+)\s+([A-Za-z]\w*)\s*=\s*(\S.*)", line)
        if m:
            consts.append((m.group(1), m.group(2), m.group(3).strip()))
            continue
        m = re.fullmatch(r"(\S+)\s+([a-z]\w*)(\s+\S.*)?", line)
        if not m:
            raise ValueError("cannot read .msg line %r" % line)
        if m.group(3):
            raise ValueError("field %s has a default value, which the IDL cannot express" % m.group(2))
        fields.append((m.group(1), m.group(2)))
    return fields, consts


def compare(idl, msgs):
    """Differences between the parsed IDL and {Name: (fields, constants)} of the .msg files."""
    problems = []
    names = set(idl["structs"]) | set(idl["constants"])
    for name in sorted(names - set(msgs)):
        problems.append("%s: in idl/qtraj.idl, no %s.msg" % (name, name))
    for name in sorted(set(msgs) - names):
        problems.append("%s.msg: no %s_ or %s_Constants in idl/qtraj.idl" % (name, name, name))
    for name in sorted(names & set(msgs)):
        fields, consts = msgs[name]
        want_fields = idl["structs"].get(name, [])
        want_consts = idl["constants"].get(name, [])
        if fields != want_fields:
            for i in range(max(len(fields), len(want_fields))):
                a = want_fields[i] if i < len(want_fields) else None
                b = fields[i] if i < len(fields) else None
                if a != b:
                    problems.append("%s field %d: IDL has %s, %s.msg has %s" % (
                        name, i + 1, " ".join(a) if a else "nothing", name, " ".join(b) if b else "nothing"))
                    break
        if consts != want_consts:
            problems.append("%s constants: IDL %s, %s.msg %s" % (name, want_consts, name, consts))
    return problems


def size_value(text):
    m = re.fullmatch(r"\s*(\d+)\s*(B|KB|kB|KiB|MB|MiB|GB|GiB)?\s*", text)
    if not m:
        raise ValueError("cannot read size %r" % text)
    # Read decimal units as decimal: the conservative reading of Cyclone's sizes.
    scale = {None: 1, "B": 1, "KB": 1000, "kB": 1000, "KiB": 1024, "MB": 1000 ** 2, "MiB": 1024 ** 2,
             "GB": 1000 ** 3, "GiB": 1024 ** 3}[m.group(2)]
    return int(m.group(1)) * scale


def header_constant(hpp, name):
    m = re.search(r"k%s\s*=\s*([^;]+);" % name, hpp)
    if not m:
        raise ValueError("idl/qtraj_dds.hpp has no k%s" % name)
    expr = m.group(1)
    m2 = re.fullmatch(r"\s*size_t\{(\d+)\}\s*<<\s*(\d+)\s*", expr)
    if m2:
        return int(m2.group(1)) << int(m2.group(2))
    return int(expr.strip())


def check_limits(root):
    problems = []
    hpp = (root / "idl/qtraj_dds.hpp").read_text()
    largest = max(header_constant(hpp, "MaxTrajectoryBytes"), header_constant(hpp, "MaxTransportTaskBytes"),
                  8 * header_constant(hpp, "MaxMpcStates") + 8 * header_constant(hpp, "MaxMpcControls"))
    margin = 64 * 1024  # the samples' other fields
    for xml in sorted(root.glob("deploy/cyclonedds-*.xml")):
        m = re.search(r"<MaxSampleSize>([^<]+)</MaxSampleSize>", xml.read_text())
        if not m:
            problems.append("%s: no Internal/MaxSampleSize (Cyclone's default is 2 GiB)" % xml.name)
        elif size_value(m.group(1)) < largest + margin:
            problems.append("%s: MaxSampleSize %s is below the largest sample the limits allow (%d B)" % (
                xml.name, m.group(1), largest + margin))
    version = header_constant(hpp, "ProtocolVersion")
    if "protocol version %d" % version not in (root / "idl/qtraj.idl").read_text():
        problems.append("idl/qtraj.idl does not name protocol version %d (kProtocolVersion)" % version)
    return problems


def load(root):
    idl = parse_idl((root / "idl/qtraj.idl").read_text())
    msgs = {p.stem: parse_msg(p.read_text()) for p in sorted((root / "idl/ros2/qtraj/msg").glob("*.msg"))}
    return idl, msgs


def self_test(root):
    idl, msgs = load(root)
    assert not compare(idl, msgs), "the real files must agree for the self-test"
    cases = []
    m = copy.deepcopy(msgs)  # a field added to the IDL only
    i2 = copy.deepcopy(idl)
    i2["structs"]["PlanReply"].append(("float64", "new_figure"))
    cases.append(("field added to the IDL", i2, msgs))
    m = copy.deepcopy(msgs)  # a field added to a .msg only
    m["MpcReply"][0].insert(3, ("int32", "extra"))
    cases.append(("field added to a .msg", idl, m))
    m = copy.deepcopy(msgs)  # a type changed
    f = m["ServerStatus"][0]
    f[0] = ("string<=64", "server_key")
    cases.append(("key type changed", idl, m))
    m = copy.deepcopy(msgs)  # two fields swapped
    f = m["PlanRequest"][0]
    f[2], f[3] = f[3], f[2]
    cases.append(("fields reordered", idl, m))
    m = copy.deepcopy(msgs)  # a constant missing
    m["SolveStatus"] = (m["SolveStatus"][0], m["SolveStatus"][1][:-1])
    cases.append(("constant removed", idl, m))
    m = copy.deepcopy(msgs)  # a whole message missing
    del m["RequestId"]
    cases.append(("message removed", idl, m))
    # The IDL parser reads what idlc reads: a member added in the IDL text is seen.
    text = (root / "idl/qtraj.idl").read_text().replace(
        "double dense_check_rate_hz;", "double dense_check_rate_hz;\n    sequence<double, 8> extra_m;")
    cases.append(("member added in the IDL text", parse_idl(text), msgs))
    failed = [name for name, i, ms in cases if not compare(i, ms)]
    for name, i, ms in cases:
        print("%-32s -> %s" % (name, compare(i, ms)[:1]))
    if failed:
        print("self-test: not detected: %s" % ", ".join(failed))
        return 1
    print("self-test: all %d planted differences detected" % len(cases))
    return 0


def main(argv):
    args = [a for a in argv[1:] if not a.startswith("--")]
    root = pathlib.Path(args[0] if args else pathlib.Path(__file__).resolve().parents[2])
    if "--self-test" in argv:
        return self_test(root)
    idl, msgs = load(root)
    problems = compare(idl, msgs) + check_limits(root)
    for p in problems:
        print("contract mismatch: " + p)
    if problems:
        return 1
    print("contract: %d types and %d constant sets agree between idl/qtraj.idl and idl/ros2/qtraj/msg; "
          "MaxSampleSize above the payload limits" % (len(idl["structs"]), len(idl["constants"])))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
