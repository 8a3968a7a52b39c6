#!/usr/bin/env python3
"""Write the binary FileDescriptorSets of the Foxglove messages lidarflow writes.

MCAP's protobuf profile stores a schema as a serialized FileDescriptorSet holding
the message's file and every file it imports. This script takes them from the
`foxglove-schemas-protobuf` package (the schemas' upstream distribution) and
writes one `.bin` per message into data_schema/foxglove/, with a readable dump.

    python3 tools/foxglove_descriptors.py
"""
import pathlib

from google.protobuf import descriptor_pb2
from foxglove_schemas_protobuf.PointCloud_pb2 import PointCloud
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform

OUT = pathlib.Path(__file__).resolve().parent.parent / "data_schema" / "foxglove"


def descriptor_set(message_cls):
    fds = descriptor_pb2.FileDescriptorSet()
    seen = set()

    def add(file_desc):
        if file_desc.name in seen:
            return
        seen.add(file_desc.name)
        for dep in file_desc.dependencies:
            add(dep)
        proto = descriptor_pb2.FileDescriptorProto()
        file_desc.CopyToProto(proto)
        fds.file.append(proto)

    add(message_cls.DESCRIPTOR.file)
    return fds


def main():
    OUT.mkdir(parents=True, exist_ok=True)
    for cls in (PointCloud, SceneUpdate, FrameTransform):
        fds = descriptor_set(cls)
        name = cls.DESCRIPTOR.full_name
        (OUT / f"{name}.bin").write_bytes(fds.SerializeToString(deterministic=True))
        files = ", ".join(f.name for f in fds.file)
        print(f"{name}: {len(fds.file)} files ({files})")


if __name__ == "__main__":
    main()
