#!/bin/sh
# The vcan HIL suite, run inside the VM by tests/hil/run-vm.sh (busybox sh).
# It drives the real binaries and can-utils and writes what they produced
# into $1; the host-side test (tests/tests/hil_vcan.rs) checks it.
R=${1:?results dir}
fail=0
step() { echo "== $*"; }
must() { if "$@"; then echo "ok: $*"; else echo "FAILED ($?): $*"; fail=1; fi; }
# Waits (up to 30 s, the TCG VM can be slow on a loaded host) until file $1
# matches $2: a started bridge prints "<-> iceoryx2" once its services exist.
wait_for() {
    n=0
    while ! grep -q "$2" "$1" 2>/dev/null; do
        n=$((n+1)); if [ $n -gt 300 ]; then echo "FAILED: no '$2' in $1 after 30 s"; fail=1; return 1; fi
        sleep 0.1
    done
}
bridge_up() { wait_for "$1" '<-> iceoryx2'; }
# Waits (up to 30 s) until file $1 has at least $2 lines.
wait_lines() {
    n=0
    while [ "$(wc -l < "$1" 2>/dev/null || echo 0)" -lt "$2" ]; do
        n=$((n+1)); if [ $n -gt 300 ]; then echo "FAILED: $1 has fewer than $2 lines after 30 s"; fail=1; return 1; fi
        sleep 0.1
    done
}

step "vcan0 up (CAN FD MTU)"
must can-bridge vcan vcan0 --fd
cat /sys/class/net/vcan0/mtu

if [ "${2:-}" = bench ]; then
    # Benchmarks (tests/src/bin/bridge-bench.rs reads these), not tests.
    B=$R/bench; mkdir -p $B
    # "bench flash": new weights over CAN against the kernel's ISO-TP
    # moving the same bytes (tests/src/bin/flash-bench.rs reads these).
    if [ "${3:-}" = flash ]; then
        F=/hil/flash
        ecu --interface vcan0 --policy /hil/loop/policy.hgdl --hz 20 --uds-key $F/ecu.key.pub \
            --uds-secret c0ffee00 > $B/flash.ecu.out 2>&1 & ECU=$!
        sleep 1
        slot=b
        flash() { # name tester-interface image fd-flag
            hil-sim time can-bridge flash $3 --interface $2 --slot $slot --secret c0ffee00 $4 > $B/$1 2>&1
            # The activated slot drives: the next download goes to the other.
            if [ $slot = b ]; then slot=a; else slot=b; fi
        }
        i=1
        while [ $i -le ${FLASH_ROUNDS:-5} ]; do
            for c in cnn.fd mlp.classic; do
                img=$F/cnn.img; L=""; FD=""
                [ $c = mlp.classic ] && img=$F/good.img
                [ $c = cnn.fd ] && { L="-L 72:64:1"; FD="--fd"; }
                # The whole UDS sequence through firmware-core's ISO-TP, then
                # through the kernel's (the socket calls isotpsend makes).
                flash flash.$c.$i.txt vcan0 $img "$FD"
                flash kernel.$c.$i.txt isotp:vcan0 $img "$FD"
                # isotpsend itself, one process per TransferData message (this
                # can-utils has no -l), to isotprecv on ids the ECU ignores.
                n=$(sed -n 's/.* in \([0-9]*\) blocks.*/\1/p' $B/flash.$c.$i.txt)
                isotprecv -s 7E9 -d 7E1 -l -b 32 $L vcan0 > /dev/null 2>&1 & RX=$!
                sleep 0.3
                hil-sim time sh -c "k=0; while [ \$k -lt ${n:-1} ]; do isotpsend -s 7E1 -d 7E9 -D 4095 -b $L vcan0 || exit 1; k=\$((k+1)); done" \
                    > $B/isotpsend.$c.$i.txt 2>&1
                # The same number of processes sending a single frame each: their start-up.
                hil-sim time sh -c "k=0; while [ \$k -lt ${n:-1} ]; do isotpsend -s 7E1 -d 7E9 -D 7 $L vcan0 || exit 1; k=\$((k+1)); done" \
                    > $B/isotpsend-sf.$c.$i.txt 2>&1
                sleep 0.3; kill $RX; wait $RX 2>/dev/null
            done
            i=$((i+1))
        done
        kill $ECU; wait $ECU
        exit 0
    fi
    # "bench load [SECONDS]": the sustained-load rows only (SECONDS each).
    if [ "${3:-}" = load ]; then LOAD_S=${4:-60}; MAX_S=${4:-25}; else
    step "bench: iceoryx2 hops in the VM"
    can-bridge bench shm --n 20000 > $B/shm.txt 2>/dev/null
    step "bench: round trips, canfdtest alone and through the bridge"
    # RTT_ROUNDS rounds, each timing canfdtest, a plain socket client, then
    # the bridge in event mode, then in poll mode, then canfdtest, the
    # socket client and the event bridge all on vCPU 0 (RTT_N round trips each):
    # the VM's speed drifts within a run, so each ratio compares neighbours
    # in time.
    canfdtest vcan0 > /dev/null 2>&1 & DUT=$!
    sleep 0.5
    i=1
    while [ $i -le ${RTT_ROUNDS:-5} ]; do
        ( time canfdtest -g -f 1 -l ${RTT_N:-2000} vcan0 > /dev/null ) 2> $B/canfdtest_time.$i.txt
        # The same round trip from a plain SocketCAN client (no bridge).
        can-bridge bench rtt-socket --interface vcan0 --n ${RTT_N:-2000} > $B/rtt_socket.$i.txt 2>/dev/null
        can-bridge run --interface vcan0 --raw-rx > $B/rtt_bridge.$i.out 2>&1 & BR=$!
        bridge_up $B/rtt_bridge.$i.out
        sleep 0.5
        can-bridge bench rtt --n ${RTT_N:-2000} > $B/rtt.$i.txt 2>/dev/null
        kill $BR; wait $BR
        # The bridge's latency mode: it and the client spin instead of blocking.
        can-bridge run --interface vcan0 --raw-rx --latency poll > $B/rtt_poll_bridge.$i.out 2>&1 & BR=$!
        bridge_up $B/rtt_poll_bridge.$i.out
        sleep 0.5
        can-bridge bench rtt --wait poll --n ${RTT_N:-2000} > $B/rtt_poll.$i.txt 2>/dev/null
        kill $BR; wait $BR
        # All of it again on vCPU 0 (the DUT, canfdtest's generator, the
        # clients, the bridge with its own --cpus): every wake-up is then a
        # context switch on one vCPU, none has to wake the other.
        kill $DUT; wait $DUT 2>/dev/null
        taskset -c 0 canfdtest vcan0 > /dev/null 2>&1 & DUT=$!
        sleep 0.5
        ( time taskset -c 0 canfdtest -g -f 1 -l ${RTT_N:-2000} vcan0 > /dev/null ) 2> $B/canfdtest_time_cpu0.$i.txt
        can-bridge bench rtt-socket --cpus 0 --interface vcan0 --n ${RTT_N:-2000} > $B/rtt_socket_cpu0.$i.txt 2>/dev/null
        can-bridge run --cpus 0 --interface vcan0 --raw-rx > $B/rtt_bridge_cpu0.$i.out 2>&1 & BR=$!
        bridge_up $B/rtt_bridge_cpu0.$i.out
        sleep 0.5
        can-bridge bench rtt --cpus 0 --n ${RTT_N:-2000} > $B/rtt_cpu0.$i.txt 2>/dev/null
        kill $BR; wait $BR
        kill $DUT; wait $DUT 2>/dev/null
        canfdtest vcan0 > /dev/null 2>&1 & DUT=$!
        sleep 0.5
        i=$((i+1))
    done
    kill $DUT; wait $DUT 2>/dev/null
    # "bench rtt": the round trips only.
    [ "${3:-}" = rtt ] && exit 0
    fi
    load() { # name seconds cangen-args...
        name=$1; secs=$2; shift 2
        # A log limit above what the run writes (no rotation), so that one
        # file holds every frame.
        can-bridge run --interface vcan0 --record /tmp/$name.log --max-bytes 536870912 > $B/$name.bridge.out 2>&1 & BR=$!
        # candump with a receive queue as large as the bridge's, so that the
        # reference itself loses nothing.
        candump -r 33554432 -L vcan0 > /tmp/$name.candump & CD=$!
        sleep 0.5
        # For SECONDS of wall time (cangen stops cleanly on timeout's SIGTERM).
        ( time timeout $secs cangen vcan0 "$@" ) 2> $B/$name.time.txt || true
        sleep 1
        kill $BR; wait $BR; kill $CD
        echo "candump $(wc -l < /tmp/$name.candump) bridge $(wc -l < /tmp/$name.log)" > $B/$name.counts.txt
        # Gapless: the bridge's log is candump's, line for line (frames only;
        # compared by digest, without a second copy of either in the VM's RAM).
        a=$(cut -d' ' -f3- /tmp/$name.candump | md5sum); b=$(cut -d' ' -f3- /tmp/$name.log | md5sum)
        if [ "$a" = "$b" ]; then echo identical >> $B/$name.counts.txt; else echo differ >> $B/$name.counts.txt; fi
        rm -f /tmp/$name.log /tmp/$name.candump
    }
    # Saturation rates in bursts: under TCG each of cangen's sleeps lasts
    # some 3 ms longer than asked and a frame takes ~70 µs to send, so
    # single frames 125 µs apart come out at ~1 400 frames/s. Sustained,
    # cangen, candump and the bridge on the VM's 2 vCPUs carry 8 500-12 900
    # frames/s at most (the -g 0 rows), and the VM's speed drifts: held for
    # 60 s, bursts of 400 classic frames per 1 ms sleep came out at 7 717-
    # 8 775 frames/s, under the bus's 8 000 in one run, so the rows send
    # 1 000 classic (400 CAN FD) frames per sleep. Each row runs for its
    # time, and the rate is measured.
    step "bench: classic CAN at 1 Mbit/s saturation"
    load classic ${LOAD_S:-60} -g 1 -c 1000 -I 0C1 -L 8 -D i
    step "bench: CAN FD 64 bytes, BRS"
    load fd ${LOAD_S:-60} -f -b -g 1 -c 400 -I 3A0 -L 64 -D i
    # As fast as cangen can send in the VM (no gap): what the bridge keeps up with.
    step "bench: classic CAN at cangen's maximum rate"
    load classic-max ${MAX_S:-25} -g 0 -I 0C1 -L 8 -D i
    step "bench: CAN FD 64 bytes, BRS, at cangen's maximum rate"
    load fd-max ${MAX_S:-25} -f -b -g 0 -I 3A0 -L 64 -D i
    exit 0
fi

# 1. Interop with can-utils --------------------------------------------------
step "interop"
D=$R/interop; mkdir -p $D
candump -L vcan0 > $D/candump.log & CD=$!
can-bridge run --interface vcan0 --record $D/bridge.log --record-foreign --raw-rx > $D/bridge.out 2>&1 & BR=$!
bridge_up $D/bridge.out
sleep 0.5
# can-utils -> bridge: every log form the bus can carry.
for f in 0C1#1122334455667788 123#DEADBEEF 12345678#0011 7FF#R 1A0#R3 3F0#  \
         3A0##1000102030405060708090A0B0C0D0E0F101112131415161718191A1B1C1D1E1F202122232425262728292A2B2C2D2E2F303132333435363738393A3B3C3D3E3F \
         555##3AABB 1FFFFFFF##0; do
    must cansend vcan0 $f
done
cat > $D/tx.log <<'EOF'
(1700000000.000000) vcan0 0C1#00100A0000000000
(1700000000.001000) vcan0 1ABCDEF0#CAFE
(1700000000.002000) vcan0 3A0##500112233445566778899AABBCCDDEEFF
(1700000000.003000) vcan0 321#R
(1700000000.004000) vcan0 400#
EOF
# bridge -> bus: frames published on hugdrl/can/tx, sent by the bridge.
must can-bridge replay $D/tx.log --to-shm --speed 0
# 9 received + 5 sent frames in the bridge's log, then candump's last.
wait_lines $D/bridge.log 14
sleep 0.5
kill $BR; wait $BR; echo "bridge exit $?" >> $D/bridge.out
kill $CD

# 2. Closed loop over a whole episode ----------------------------------------
run_loop() { # name steering-log sample-wait-ms
    L=$R/$1; mkdir -p $L
    can-bridge run --interface vcan0 --record $L/bridge.log > $L/bridge.out 2>&1 & BR=$!
    bridge_up $L/bridge.out
    ecu --interface vcan0 --policy /hil/loop/policy.hgdl --clock sim --hz 20 --trace $L/ecu.csv \
        --episodes 1 --sample-wait-ms $3 > $L/ecu.out 2>&1 & ECU=$!
    sleep 1
    hil-sim run $L --max-steps 240 > $L/sim.out 2>&1 & SIM=$!
    sleep 0.2
    canplayer -I $2 > $L/canplayer.out 2>&1 &
    CP=$!
    wait $SIM; echo "sim exit $?" >> $L/sim.out
    wait $CP
    sleep 0.5
    kill $ECU 2>/dev/null; wait $ECU
    kill $BR; wait $BR; echo "bridge exit $?" >> $L/bridge.out
}
step "closed loop"
run_loop loop /hil/loop/steering.log 3000
cat $R/loop/sim.out

# 3. Faults: the steering stops for 1 s, and frames with a bad CRC ---------
step "faults"
awk '{ t = substr($1, 2, 17) + 0; if (t < 1700000003.0 || t >= 1700000004.0) print }' \
    /hil/loop/steering.log > /tmp/gap.log
( sleep 3; for i in 1 2 3; do cansend vcan0 0C1#0011000000000000; sleep 0.3; done ) &
run_loop faults /tmp/gap.log 300
cat $R/faults/sim.out

# 4. The interface goes down and up under the bridge, then bus-off ----------
step "link down/up"
D=$R/updown; mkdir -p $D
can-bridge run --interface vcan0 --record $D/bridge.log > $D/bridge.out 2>&1 & BR=$!
bridge_up $D/bridge.out
i=0
while [ $i -lt 20 ]; do cansend vcan0 $(printf '0C1#%016X' $i); i=$((i+1)); done
sleep 0.2
must can-bridge link vcan0 down
sleep 0.3
cansend vcan0 0C1#FFFFFFFFFFFFFFFF 2>/dev/null && echo "sent while down?!"
must can-bridge link vcan0 up
sleep 0.3
while [ $i -lt 40 ]; do cansend vcan0 $(printf '0C1#%016X' $i); i=$((i+1)); done
# Bus-off: vcan has no controller, so the error frame a controller's driver
# would raise (CAN_ERR_FLAG | CAN_ERR_BUSOFF) is injected; then traffic goes on.
must cansend vcan0 20000040#0000000000000000
while [ $i -lt 50 ]; do cansend vcan0 $(printf '0C1#%016X' $i); i=$((i+1)); done
sleep 0.5
if kill -0 $BR; then echo "bridge alive after down/up"; else echo "bridge died"; fail=1; fi
kill $BR; wait $BR; echo "bridge exit $?" >> $D/bridge.out

# 5. A shared-memory client killed with SIGKILL while the bridge runs -------
step "client killed -9"
D=$R/client; mkdir -p $D
can-bridge run --interface vcan0 --record $D/bridge.log --raw-rx > $D/bridge.out 2>&1 & BR=$!
bridge_up $D/bridge.out
can-bridge listen > $D/a.log 2> $D/a.err & A=$!
wait_for $D/a.err 'stdout'
i=0
while [ $i -lt 10 ]; do cansend vcan0 $(printf '0C1#%016X' $i); i=$((i+1)); done
wait_lines $D/a.log 10
kill -9 $A; wait $A 2>/dev/null
# Published while the dead client's connection is still there.
while [ $i -lt 20 ]; do cansend vcan0 $(printf '0C1#%016X' $i); i=$((i+1)); done
sleep 0.3
# A new client on the same services (it cleans the dead one's node first).
can-bridge listen --count 10 > $D/b.log 2> $D/b.err & B=$!
wait_for $D/b.err 'stdout'
sleep 0.3
while [ $i -lt 30 ]; do cansend vcan0 $(printf '0C1#%016X' $i); i=$((i+1)); done
wait $B; echo "client exit $?" >> $D/b.err
if kill -0 $BR; then echo "bridge alive after the client's crash"; else echo "bridge died"; fail=1; fi
kill $BR; wait $BR; echo "bridge exit $?" >> $D/bridge.out

# 6. kill -9 under load: the log misses nothing it acted on ----------------
step "kill -9 under load"
D=$R/kill; mkdir -p $D
candump -L vcan0 > $D/candump.log & CD=$!
can-bridge run --interface vcan0 --record $D/bridge.log > $D/bridge.out 2>&1 & BR=$!
bridge_up $D/bridge.out
cangen vcan0 -g 0.5 -I 0C1 -L 8 -D i -n 4000 & CG=$!
sleep 1
kill -9 $BR
wait $CG
sleep 0.3
kill $CD

# 7. The log's disk fills up and frees again: bridged all along, the gap named
step "full disk"
D=$R/full; mkdir -p $D /full
mount -t tmpfs -o size=64k tmpfs /full
candump -L vcan0 > $D/candump.log & CD=$!
can-bridge run --interface vcan0 --record /full/bridge.log --raw-rx --health-every-s 1 > $D/bridge.out 2>&1 & BR=$!
bridge_up $D/bridge.out
can-bridge listen > $D/listen.log 2> $D/listen.err & L=$!
wait_for $D/listen.err 'stdout'
i=0
while [ $i -lt 20 ]; do cansend vcan0 $(printf '0C1#%016X' $i); i=$((i+1)); done
dd if=/dev/zero of=/full/fill bs=1024 2>/dev/null
# The log's last page may still take some lines: send until the bridge says.
while ! grep -q 'not recorded' $D/bridge.out && [ $i -lt 2000 ]; do
    cansend vcan0 $(printf '0C1#%016X' $i); i=$((i+1))
done
j=$((i+20))
while [ $i -lt $j ]; do cansend vcan0 $(printf '0C1#%016X' $i); i=$((i+1)); done
rm /full/fill
j=$((i+20))
while [ $i -lt $j ]; do cansend vcan0 $(printf '0C1#%016X' $i); i=$((i+1)); done
wait_for $D/bridge.out 'recording again'
wait_lines $D/listen.log $i
# A health line (every 1 s) after the gap.
sleep 1.5
kill $BR; wait $BR; echo "bridge exit $?" >> $D/bridge.out
kill $L $CD
echo $i > $D/sent
cp /full/bridge.log $D/bridge.log
umount /full

# 8. Weights over CAN: the kernel's ISO-TP as a tester, then signed downloads
step "weights over CAN"
D=$R/flash; mkdir -p $D
F=/hil/flash
candump -L vcan0,3F0:7FF > $D/status.log & CD=$!
candump -L vcan0,7E0:7F0 > $D/uds.log & CDU=$!
UDS="--uds-key $F/ecu.key.pub --uds-secret c0ffee00 --uds-slots /tmp/slots"
ecu --interface vcan0 --policy /hil/loop/policy.hgdl --hz 20 $UDS > $D/ecu.out 2>&1 & ECU=$!
sleep 1
# A single frame, then a request in a first and consecutive frames (the
# ECU's endpoint sends the flow control the kernel waits for).
# (isotprecv takes one message per run: its output is written at exit.)
for req in "10 03" "34 00 44 00 00 00 01 00 00 01 00 00 00 00 00 00 00 00 00 00"; do
    timeout 5 isotprecv -s 7E0 -d 7E8 vcan0 >> $D/isotp.txt & RX=$!
    sleep 0.2
    echo "$req" | isotpsend -s 7E0 -d 7E8 vcan0
    wait $RX
done
# A forged image (refused; slot A keeps driving), then a good one.
can-bridge flash $F/forged.img --interface vcan0 --slot b --secret c0ffee00 > $D/forged.out 2>&1
echo "exit $?" >> $D/forged.out
can-bridge flash $F/good.img --interface vcan0 --slot b --secret c0ffee00 > $D/good.out 2>&1
echo "exit $?" >> $D/good.out
sleep 0.5
# Downloads broken off (slot B drives on): a TransferData message stalled
# past N_Cr and then S3, and an ECUReset mid-download.
hil-sim uds-abort $F/third.img --slot a --secret c0ffee00 --blocks 1 --then stall > $D/stall.out 2>&1
echo "exit $?" >> $D/stall.out
hil-sim uds-abort $F/third.img --slot a --secret c0ffee00 --blocks 1 --then reset > $D/reset.out 2>&1
echo "exit $?" >> $D/reset.out
# POLICY_STATUS goes out every 100 ms: the reset's dropped download must
# show in one before the next tester's fault replaces it (~90 ms later).
sleep 0.5
# Faults on the bus, each in a download into slot A (B drives on): a lost,
# a repeated and a bit-flipped consecutive frame, a storm of WAIT flow
# controls under the ECU's id, and a download without SecurityAccess. The
# pause lets the ECU's N_Cr (1 s) pass before the next tester starts.
for fault in lose-cf repeat-cf flip-bit wait-storm locked; do
    hil-sim uds-fault $F/third.img --slot a --secret c0ffee00 --fault $fault > $D/$fault.out 2>&1
    echo "exit $?" >> $D/$fault.out
    sleep 1.5
done
# A blob damaged before it was signed: its signature verifies, its CRC not.
can-bridge flash $F/broken.img --interface vcan0 --slot a --secret c0ffee00 > $D/broken.out 2>&1
echo "exit $?" >> $D/broken.out
# A third image through the kernel's ISO-TP sockets as the tester's transport,
# into slot A (B drives now).
can-bridge flash $F/third.img --interface isotp:vcan0 --slot a --secret c0ffee00 > $D/kernel.out 2>&1
echo "exit $?" >> $D/kernel.out
sleep 0.5
kill $ECU; wait $ECU
kill $CD $CDU
cat $D/good.out $D/kernel.out
# A restart: the slot activated last drives again (its image checked anew);
# with one byte of that slot damaged, the slot activated before it; with
# both damaged, --policy.
candump -L -n 5 vcan0,3F0:7FF > $D/restart.log & CD=$!
ecu --interface vcan0 --policy /hil/loop/policy.hgdl --hz 20 $UDS > $D/restart.out 2>&1 & ECU=$!
wait $CD; kill $ECU; wait $ECU
for s in a b; do
    printf '\377' | dd of=/tmp/slots/slot-$s.bin bs=1 seek=100 conv=notrunc 2>/dev/null
    candump -L -n 5 vcan0,3F0:7FF > $D/damaged-$s.log & CD=$!
    ecu --interface vcan0 --policy /hil/loop/policy.hgdl --hz 20 $UDS > $D/damaged-$s.out 2>&1 & ECU=$!
    wait $CD; kill $ECU; wait $ECU
done
# Two testers at once on the one physical address (ISO 14229 serves one):
# each flashes the second image into slot B of an ECU with slots in memory.
candump -L vcan0,3F0:7FF > $D/two.log & CD=$!
ecu --interface vcan0 --policy /hil/loop/policy.hgdl --hz 20 --uds-key $F/ecu.key.pub --uds-secret c0ffee00 > $D/two.ecu.out 2>&1 & ECU=$!
sleep 1
can-bridge flash $F/good.img --interface vcan0 --slot b --secret c0ffee00 > $D/tester1.out 2>&1 & T1=$!
can-bridge flash $F/good.img --interface vcan0 --slot b --secret c0ffee00 > $D/tester2.out 2>&1
echo "exit $?" >> $D/tester2.out
wait $T1; echo "exit $?" >> $D/tester1.out
sleep 1
kill $ECU; wait $ECU; kill $CD

# 9. New weights between two episodes of a running closed loop: the ECU
# (slots in memory) takes the download while the bridge and the simulator
# stay up, and the second episode is driven by the flashed policy.
step "policy swap between episodes"
L=$R/swap; mkdir -p $L/1 $L/2
can-bridge run --interface vcan0 --record $L/bridge.log > $L/bridge.out 2>&1 & BR=$!
bridge_up $L/bridge.out
ecu --interface vcan0 --policy /hil/loop/policy.hgdl --clock sim --hz 20 --trace $L/ecu.csv --episodes 2 \
    --sample-wait-ms 3000 --uds-key /hil/flash/ecu.key.pub --uds-secret c0ffee00 > $L/ecu.out 2>&1 & ECU=$!
sleep 1
for ep in 1 2; do
    if [ $ep = 2 ]; then
        can-bridge flash /hil/flash/good.img --interface vcan0 --slot b --secret c0ffee00 > $L/flash.out 2>&1
        echo "exit $?" >> $L/flash.out
        steering=/hil/swap/steering.log
    else
        steering=/hil/loop/steering.log
    fi
    hil-sim run $L/$ep --max-steps 240 > $L/$ep/sim.out 2>&1 & SIM=$!
    sleep 0.2
    canplayer -I $steering > $L/$ep/canplayer.out 2>&1 & CP=$!
    wait $SIM; echo "sim exit $?" >> $L/$ep/sim.out
    wait $CP
done
sleep 0.5
kill $ECU 2>/dev/null; wait $ECU
kill $BR; wait $BR; echo "bridge exit $?" >> $L/bridge.out
cat $L/1/sim.out $L/2/sim.out

# 10. ISO-TP against the kernel's: a 300-byte message each way, classic and
# CAN FD, block sizes 0/1/8, STmin 0 and 5 ms (the receiver announces both).
step "ISO-TP against the kernel's"
D=$R/isotp; mkdir -p $D
MSG=$(i=0; while [ $i -lt 300 ]; do printf '%02X ' $((i % 256)); i=$((i+1)); done)
echo "$MSG" > $D/msg.txt
for bs in 0 1 8; do for st in 0 5; do for ll in classic fd; do
    L=""; F=""; [ $ll = fd ] && { L="-L 72:64:1"; F="--fd"; }
    # The kernel sends, firmware-core's receiver answers with bs and st.
    hil-sim isotp-recv --bs $bs --st-min-us $((st * 1000)) > $D/k2f.$bs.$st.$ll.txt 2>&1 & RX=$!
    sleep 0.3
    echo "$MSG" | isotpsend -s 7E0 -d 7E8 $L vcan0 2>> $D/k2f.$bs.$st.$ll.txt
    wait $RX; echo "exit $?" >> $D/k2f.$bs.$st.$ll.txt
    # firmware-core's sender, the kernel receives and announces bs and st.
    timeout 10 isotprecv -s 7E8 -d 7E0 -b $bs -m $st $L vcan0 > $D/f2k.$bs.$st.$ll.txt 2>&1 & RX=$!
    sleep 0.3
    candump -L vcan0,7E0:7F0 > $D/f2k.$bs.$st.$ll.wire & CDW=$!
    sleep 0.1
    hil-sim isotp-send --tx 7E0 --rx 7E8 $F $MSG > $D/f2k.$bs.$st.$ll.send 2>&1
    echo "exit $?" >> $D/f2k.$bs.$st.$ll.send
    wait $RX
    sleep 0.1; kill $CDW
done; done; done

step "done"
exit $fail
