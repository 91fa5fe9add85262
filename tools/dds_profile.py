#!/usr/bin/env python3
"""Write a Fast DDS profile for this host from one of the project's profiles.

env.sh runs it for ISO_DDS_PROFILE=lab; test/test_lab_network.py runs it for the
profiles of its network namespaces. Standard library only, so it runs before (or
without) the ROS environment.

    dds_profile.py --template config/fastdds_lab_network.xml \\
        --address 192.168.77.10 --peer 192.168.77.20 --out-dir log/dds
        fills in the template's EDIT lines (see the comments there): the UDPv4
        whitelist becomes [address, 127.0.0.1], the unicast locator lists
        [address], the initial peers [127.0.0.1] + the peers; the file name is
        derived from the settings (two shells with different peers must not
        overwrite each other's file); prints the path written.
    --no-shm  also drops the shared-memory transport: two network namespaces of
        one machine share /dev/shm, so a test whose result must depend on the
        network uses UDP only (see test/test_lab_network.py).
    --output FILE  writes FILE instead of a name in --out-dir.

Without --address the template's addresses stay as they are (used with --no-shm
on the loopback profile). Refuses an address that is not an IPv4 unicast address
(0.0.0.0, loopback or multicast as this host's lab address would defeat the
whitelist); warns if --address is not one of this host's addresses yet: Fast DDS
then cannot open the receive sockets of its locators (seen: the process holds
only a send socket on 127.0.0.1 and discovers nothing).
"""
import argparse
import hashlib
import ipaddress
import os
import socket
import sys
import tempfile
import xml.etree.ElementTree as ET

NS = 'http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles'
LOOPBACK = '127.0.0.1'


class ProfileError(Exception):
    pass


def _q(tag):
    return f'{{{NS}}}{tag}'


def _unicast_ipv4(text, what):
    try:
        address = ipaddress.IPv4Address(text.strip())
    except ValueError:
        raise ProfileError(f'{what} {text!r} is not an IPv4 address') from None
    if address.is_unspecified or address.is_multicast or address.is_loopback \
            or address == ipaddress.IPv4Address('255.255.255.255'):
        raise ProfileError(f'{what} {text!r}: give a unicast address of the rig network '
                           '(not 0.0.0.0, loopback, multicast or broadcast)')
    return str(address)


def split_peers(values):
    """Peers from repeated options and/or one string separated by spaces or commas."""
    peers = []
    for value in values:
        for part in value.replace(',', ' ').split():
            peers.append(part)
    return peers


def _locator(parent, address):
    locator = ET.SubElement(parent, _q('locator'))
    udp = ET.SubElement(locator, _q('udpv4'))
    ET.SubElement(udp, _q('address')).text = address
    return locator


def _replace_children(element, tag, make):
    """Drop every `tag` child (and comment) of element, then add what make() adds."""
    for child in list(element):
        if child.tag == tag or child.tag is ET.Comment:
            element.remove(child)
    make(element)


def _one(root, path):
    found = root.findall(path, {'d': NS})
    if len(found) != 1:
        raise ProfileError(f'template: expected one {path}, found {len(found)}')
    return found[0]


def render(template_text, address=None, peers=(), shm=True, source='the template'):
    """The profile text: template_text with the address and peers filled in."""
    parser = ET.XMLParser(target=ET.TreeBuilder(insert_comments=True))
    root = ET.fromstring(template_text, parser=parser)
    descriptors = root.findall('d:profiles/d:transport_descriptors/d:transport_descriptor',
                               {'d': NS})
    kinds = {d.findtext(_q('transport_id')): d.findtext(_q('type')) for d in descriptors}
    participant = _one(root, 'd:profiles/d:participant')
    rtps = _one(participant, 'd:rtps')

    if address is not None:
        address = _unicast_ipv4(address, 'address')
        peers = [_unicast_ipv4(p, 'peer') for p in peers]
        if address in peers:
            raise ProfileError(f'peer {address} is this host\'s own address')
        udp = [d for d in descriptors if d.findtext(_q('type')) == 'UDPv4']
        if len(udp) != 1:
            raise ProfileError(f'template: expected one UDPv4 transport, found {len(udp)}')
        whitelist = _one(udp[0], 'd:interfaceWhiteList')

        def fill_whitelist(element):
            for value in (address, LOOPBACK):
                ET.SubElement(element, _q('address')).text = value
        _replace_children(whitelist, _q('address'), fill_whitelist)

        def fill_peers(element):
            for value in [LOOPBACK] + list(dict.fromkeys(peers)):
                _locator(element, value)
        _replace_children(_one(rtps, 'd:builtin/d:initialPeersList'), _q('locator'), fill_peers)
        for path in ('d:builtin/d:metatrafficUnicastLocatorList', 'd:defaultUnicastLocatorList'):
            _replace_children(_one(rtps, path), _q('locator'),
                              lambda element: _locator(element, address))
    elif peers:
        raise ProfileError('peers need --address')

    if not shm:
        user = _one(rtps, 'd:userTransports')
        for tid in list(user):
            if tid.tag == _q('transport_id') and kinds.get(tid.text) == 'SHM':
                user.remove(tid)
        if not any(t.tag == _q('transport_id') for t in user):
            raise ProfileError('template: no transport left without shared memory')

    settings = (f'address {address}, peers {" ".join(peers) or "none"}'
                if address is not None else 'addresses as in the template')
    note = ET.Comment(f' Generated by tools/dds_profile.py from {source} ({settings}'
                      f'{", no shared memory" if not shm else ""}); edit the template, '
                      'not this file. ')
    root.insert(0, note)
    ET.register_namespace('', NS)
    ET.indent(root, space='  ')
    body = ET.tostring(root, encoding='unicode')
    return f'<?xml version="1.0" encoding="UTF-8"?>\n{body}\n'


def is_local_address(address):
    """True if a socket can be bound to address here (it is one of this host's)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        try:
            sock.bind((address, 0))
        except OSError:
            return False
    return True


def file_name(template, address, peers, shm):
    stem = os.path.splitext(os.path.basename(template))[0]
    if address is None and shm:
        return f'{stem}.xml'
    key = f'{address} {" ".join(peers)} {shm}'.encode()
    tag = hashlib.sha1(key).hexdigest()[:8]
    return f'{stem}-{address or "template"}{"" if shm else "-noshm"}-{tag}.xml'


def write_atomically(path, text):
    """Replace path in one step: a process starting meanwhile reads the old or the new file."""
    directory = os.path.dirname(os.path.abspath(path))
    os.makedirs(directory, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=directory, prefix='.dds_profile.', suffix='.tmp')
    try:
        with os.fdopen(fd, 'w') as out:
            out.write(text)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        os.unlink(tmp)
        raise


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--template', required=True, help='the profile to start from')
    parser.add_argument('--address', help="this host's address on the rig network")
    parser.add_argument('--peer', action='append', default=[],
                        help='another host on the rig network (repeat, or several '
                        'separated by spaces or commas)')
    parser.add_argument('--no-shm', action='store_true', help='drop shared memory')
    out = parser.add_mutually_exclusive_group(required=True)
    out.add_argument('--out-dir', help='write <derived name>.xml there')
    out.add_argument('--output', help='write this file')
    args = parser.parse_args(argv)

    peers = split_peers(args.peer)
    try:
        with open(args.template, encoding='utf-8') as f:
            text = render(f.read(), args.address, peers, shm=not args.no_shm,
                          source=os.path.basename(args.template))
    except (OSError, ET.ParseError, ProfileError) as error:
        print(f'dds_profile: {error}', file=sys.stderr)
        return 1
    if args.address is not None and not is_local_address(args.address):
        print(f'dds_profile: warning: {args.address} is not an address of this host (yet); '
              'a process started before it is cannot open its DDS receive sockets and is '
              'unreachable over UDP (nothing goes elsewhere either)', file=sys.stderr)
    path = args.output or os.path.join(
        args.out_dir, file_name(args.template, args.address, peers, not args.no_shm))
    write_atomically(path, text)
    print(path)
    return 0


if __name__ == '__main__':
    sys.exit(main())
