// Package tetherdtest starts the real tetherd for tests: the binary named by
// $TETHERD (the test skips, saying so, when it is unset or missing), run from
// $TETHER_SOURCE_DIR (default: the repository root) on a free loopback port,
// with the built-in simulator.
package tetherdtest

import (
	"bufio"
	"bytes"
	"fmt"
	"io"
	"net"
	"os"
	"os/exec"
	"path/filepath"
	"runtime"
	"strings"
	"sync"
	"syscall"
	"testing"
	"time"
)

// Server is one tetherd process (restartable on the same port).
type Server struct {
	Addr string // "127.0.0.1:PORT"
	t    testing.TB
	bin  string
	dir  string
	args []string

	mu   sync.Mutex
	cmd  *exec.Cmd
	done chan struct{}
	log  bytes.Buffer
}

// SourceDir is $TETHER_SOURCE_DIR or the repository root.
func SourceDir() string {
	if d := os.Getenv("TETHER_SOURCE_DIR"); d != "" {
		return d
	}
	_, file, _, _ := runtime.Caller(0)
	return filepath.Clean(filepath.Join(filepath.Dir(file), "..", "..", "..", ".."))
}

// AssetsDir is where the shared test assets are: $TETHER_ASSETS_DIR,
// $TETHER_DEFAULT_ASSETS_DIR, or ../shared/assets from the source tree; ok
// is false when the directory does not exist.
func AssetsDir() (dir string, ok bool) {
	dir = os.Getenv("TETHER_ASSETS_DIR")
	if dir == "" {
		dir = os.Getenv("TETHER_DEFAULT_ASSETS_DIR")
	}
	if dir == "" {
		dir = filepath.Join(SourceDir(), "..", "shared", "assets")
	}
	st, err := os.Stat(dir)
	return dir, err == nil && st.IsDir()
}

// Binary is $TETHERD, or it skips t.
func Binary(t testing.TB) string {
	t.Helper()
	bin := os.Getenv("TETHERD")
	if bin == "" {
		t.Skip("TETHERD is not set: set it to a built tetherd (ctest does) to run the tests against the real server")
	}
	if st, err := os.Stat(bin); err != nil || st.IsDir() || st.Mode()&0o111 == 0 {
		t.Skipf("TETHERD=%s is not an executable file: build tetherd first", bin)
	}
	return bin
}

// FreePort returns a loopback port nobody listens on (now).
func FreePort(t testing.TB) int {
	t.Helper()
	l, err := net.Listen("tcp", "127.0.0.1:0")
	if err != nil {
		t.Fatal(err)
	}
	defer l.Close()
	return l.Addr().(*net.TCPAddr).Port
}

// Start runs tetherd (extra arguments appended) on a free port and waits
// until it serves; it is stopped when the test ends.
func Start(t testing.TB, args ...string) *Server {
	t.Helper()
	s := &Server{t: t, bin: Binary(t), dir: SourceDir(), args: args}
	s.Addr = fmt.Sprintf("127.0.0.1:%d", FreePort(t))
	t.Cleanup(func() {
		s.Stop()
		if t.Failed() {
			s.mu.Lock()
			t.Logf("tetherd output:\n%s", s.log.String())
			s.mu.Unlock()
		}
	})
	if err := s.start(); err != nil {
		t.Fatal(err)
	}
	return s
}

func (s *Server) start() error {
	var lastErr error
	// The port may still be held for a moment after a kill: retry.
	for try := 0; try < 20; try++ {
		if lastErr = s.startOnce(); lastErr == nil {
			return nil
		}
		time.Sleep(100 * time.Millisecond)
	}
	return lastErr
}

func (s *Server) startOnce() error {
	args := append([]string{"--listen", s.Addr}, s.args...)
	cmd := exec.Command(s.bin, args...)
	cmd.Dir = s.dir
	out, err := cmd.StdoutPipe()
	if err != nil {
		return err
	}
	cmd.Stderr = cmd.Stdout
	if err := cmd.Start(); err != nil {
		return fmt.Errorf("start %s: %w", s.bin, err)
	}
	ready := make(chan struct{})
	done := make(chan struct{})
	go func() {
		sc := bufio.NewScanner(out)
		sc.Buffer(make([]byte, 64*1024), 1<<20)
		signalled := false
		for sc.Scan() {
			line := sc.Text()
			s.mu.Lock()
			s.log.WriteString(line + "\n")
			s.mu.Unlock()
			if !signalled && strings.Contains(line, "serving") {
				signalled = true
				close(ready)
			}
		}
		io.Copy(io.Discard, out)
		cmd.Wait()
		close(done)
	}()
	select {
	case <-ready:
		s.mu.Lock()
		s.cmd, s.done = cmd, done
		s.mu.Unlock()
		return nil
	case <-done:
		return fmt.Errorf("tetherd %v exited before serving (%v)", args, cmd.ProcessState)
	case <-time.After(30 * time.Second):
		cmd.Process.Kill()
		<-done
		return fmt.Errorf("tetherd %v did not print \"serving\" within 30 s", args)
	}
}

// Kill ends tetherd with SIGKILL (no goodbye to the clients) and waits.
func (s *Server) Kill() { s.signal(syscall.SIGKILL, 0) }

// Stop ends tetherd with SIGTERM (streams end with UNAVAILABLE), then
// SIGKILL after 5 s.
func (s *Server) Stop() { s.signal(syscall.SIGTERM, 5*time.Second) }

func (s *Server) signal(sig syscall.Signal, grace time.Duration) {
	s.mu.Lock()
	cmd, done := s.cmd, s.done
	s.cmd = nil
	s.mu.Unlock()
	if cmd == nil {
		return
	}
	cmd.Process.Signal(sig)
	if grace > 0 {
		select {
		case <-done:
			return
		case <-time.After(grace):
			cmd.Process.Kill()
		}
	}
	<-done
}

// Restart starts tetherd again on the same address (after Kill or Stop).
func (s *Server) Restart() {
	s.t.Helper()
	if err := s.start(); err != nil {
		s.t.Fatal(err)
	}
}

// Log is tetherd's output so far.
func (s *Server) Log() string {
	s.mu.Lock()
	defer s.mu.Unlock()
	return s.log.String()
}
