// Command tether-conformance runs the shared client conformance cases
// (clients/conformance/cases.json) through the Go client's public API against
// one tetherd, printing one line per case:
//
//	PASS <name>
//	FAIL <name>: <reason>
//	SKIP <name>: <reason>
//
// and exits with 1 if any case failed (2 on a usage or set-up error).
//
//	tether-conformance --target 127.0.0.1:50051 --cases clients/conformance/cases.json [--assets DIR]
//
// The assets directory defaults to $TETHER_ASSETS_DIR, then
// $TETHER_DEFAULT_ASSETS_DIR, then ../shared/assets beside the source tree
// that holds the cases file (<root>/clients/conformance/cases.json).
package main

import (
	"context"
	"flag"
	"fmt"
	"os"
	"path/filepath"
	"time"

	tether "tether.dev/tether/clients/go"
	"tether.dev/tether/clients/go/internal/conformance"
)

func main() {
	target := flag.String("target", "127.0.0.1:50051", "tetherd address HOST:PORT")
	cases := flag.String("cases", "", "the cases file (clients/conformance/cases.json)")
	assets := flag.String("assets", "", "the test assets directory (see above for the default)")
	timeout := flag.Duration("timeout", 10*time.Second, "default deadline of unary calls")
	wait := flag.Duration("wait", 10*time.Second, "how long to wait for the server to answer first")
	flag.Usage = func() {
		fmt.Fprintf(flag.CommandLine.Output(), "usage: %s --target HOST:PORT --cases FILE [--assets DIR]\n", os.Args[0])
		flag.PrintDefaults()
	}
	flag.Parse()
	if *cases == "" || flag.NArg() > 0 {
		flag.Usage()
		os.Exit(2)
	}
	file, err := conformance.Load(*cases)
	if err != nil {
		fmt.Fprintln(os.Stderr, "tether-conformance:", err)
		os.Exit(2)
	}
	dir := *assets
	if dir == "" {
		dir = os.Getenv("TETHER_ASSETS_DIR")
	}
	if dir == "" {
		dir = os.Getenv("TETHER_DEFAULT_ASSETS_DIR")
	}
	if dir == "" {
		if abs, err := filepath.Abs(*cases); err == nil {
			dir = filepath.Join(filepath.Dir(abs), "..", "..", "..", "shared", "assets")
		}
	}
	st, err := os.Stat(dir)
	assetsOK := err == nil && st.IsDir()

	client, err := tether.New(*target, tether.WithTimeout(*timeout))
	if err != nil {
		fmt.Fprintln(os.Stderr, "tether-conformance:", err)
		os.Exit(2)
	}
	defer client.Close()
	ctx := context.Background()
	wctx, cancel := context.WithTimeout(ctx, *wait)
	err = client.WaitReady(wctx)
	cancel()
	if err != nil {
		fmt.Fprintf(os.Stderr, "tether-conformance: %s does not answer: %v\n", *target, err)
		os.Exit(2)
	}

	r := &conformance.Runner{Client: client, Assets: dir, AssetsOK: assetsOK}
	failed := 0
	for _, res := range r.RunAll(ctx, file, os.Stdout) {
		if res.Outcome == conformance.Fail {
			failed++
		}
	}
	if failed > 0 {
		os.Exit(1)
	}
}
